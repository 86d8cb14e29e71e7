"""A tracker under test that games the score, for the gate's tests.

    python3 proxy_tracker.py MODE PORT INNER_PORT -- COMMAND...

starts COMMAND (a real tracker listening on 127.0.0.1:INNER_PORT and
answering to the sender, such as ``ballrig serve --reply``), listens on
127.0.0.1:PORT, prints one line when ready, passes every datagram to it and
its answers back, except as MODE says:

- ``abstain:N``: for the first N detections after each shot event it
  answers "no track" in place of the tracker's answer (silent when unsure);
- ``late:S``: every answer goes back S seconds late.

It shares no code with the rig beyond the wire format's reference client.
"""

import heapq
import os
import select
import socket
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "clients", "python"))
import ballrig_wire as w  # noqa: E402

mode, port, inner_port = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
command = sys.argv[sys.argv.index("--") + 1:]
kind, _, arg = mode.partition(":")
if kind not in ("abstain", "late"):
    sys.exit(f"proxy_tracker.py: unknown mode {mode!r}")

tracker = subprocess.Popen(command, stdout=subprocess.PIPE)
tracker.stdout.readline()  # its ready line

outer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
inner = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
for s in (outer, inner):
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
outer.bind(("127.0.0.1", port))
inner.bind(("127.0.0.1", 0))
there = ("127.0.0.1", inner_port)
print("ready", flush=True)

rig = None
abstain = set()  # sequence numbers answered "no track"
left = 0  # detections still to abstain on in this shot
due = []  # (time, bytes) of late answers
delay = float(arg) if kind == "late" else 0.0
while tracker.poll() is None:
    timeout = max(0.0, due[0][0] - time.monotonic()) if due else 0.05
    ready, _, _ = select.select([outer, inner], [], [], timeout)
    now = time.monotonic()
    while due and due[0][0] <= now:
        outer.sendto(heapq.heappop(due)[1], rig)
    if outer in ready:
        b, rig = outer.recvfrom(2048)
        try:
            d = w.decode(b)
        except w.WireError:
            d = None
        if isinstance(d, w.Shot) and d.copy == 0:
            left = int(arg) if kind == "abstain" else 0
        elif isinstance(d, w.Detection) and d.copy == 0 and left > 0:
            left -= 1
            abstain.add(d.seq)
        inner.sendto(b, there)
    if inner in ready:
        b, _ = inner.recvfrom(2048)
        if rig is None:
            continue
        try:
            p = w.decode_prediction(b)
        except w.WireError:
            p = None  # a hello: passed on
        if p is not None and p.seq in abstain:
            b = w.encode_prediction(w.Prediction(seq=p.seq, no_track=True))
        if delay > 0:
            heapq.heappush(due, (now + delay, b))
        else:
            outer.sendto(b, rig)
