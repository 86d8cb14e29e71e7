"""What every ballrig script checks before it writes a file: that no output
is one of its inputs (the same path, a hard link or a symlink to it, a file
inside an input folder), that two outputs are not one file, and that an
output that exists is a regular file. The Rust commands make the same
checks (rig/src/cli/paths.rs); this is the scripts' copy, with no ballrig
code under it.
"""

from pathlib import Path


class Refused(Exception):
    """A path the script will not write, named with its flag."""


def _stat(p):
    try:
        return p.stat()
    except FileNotFoundError:
        return None


def check_outputs(outputs, inputs):
    """``outputs``: (flag, path) pairs the script will write (None: not
    asked); ``inputs``: (what, path) pairs it reads. Raises Refused naming
    the flag, before anything is written."""
    outputs = [(f, Path(p)) for f, p in outputs if p is not None]
    seen = []
    for flag, o in outputs:
        try:
            ost = _stat(o)
        except OSError as e:
            raise Refused(f"{flag} {o}: {e}")
        if ost is not None and not o.is_file():
            raise Refused(f"{flag} {o}: not a regular file")
        for what, p in inputs:
            p = Path(p)
            try:
                pst = p.stat()
            except OSError:
                continue  # the reader names it
            if ost is not None and (ost.st_dev, ost.st_ino) == (pst.st_dev, pst.st_ino):
                raise Refused(f"{flag} {o}: is the {what} {p} (the same file); nothing was written")
            if p.is_dir() and o.resolve().is_relative_to(p.resolve()):
                raise Refused(f"{flag} {o}: is inside the {what} {p}; nothing was written")
        for other, q, qst in seen:
            same = o.resolve() == q.resolve() or (
                ost is not None and qst is not None and (ost.st_dev, ost.st_ino) == (qst.st_dev, qst.st_ino))
            if same:
                raise Refused(f"{flag} {o}: is also {other}'s output; nothing was written")
        seen.append((flag, o, ost))
