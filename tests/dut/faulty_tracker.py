"""A deliberately faulty tracker under test, for the rig's tests.

    python3 faulty_tracker.py MODE PORT

listens on 127.0.0.1:PORT, prints one line when ready, and misbehaves as
MODE says: silent (never answers), die (exits 1 s after the first
datagram), late (answers each detection 50 ms late), garbage (answers with
damaged datagrams of every kind), unknown (names sequence numbers never
sent), flood (answers each detection twenty times), early (answers
detections not yet sent: 200 of them on the first datagram, and with each
detection's own answer one naming the detection 1,000 later), chatty (answers nothing and writes
to standard error as fast as it can).
"""

import heapq
import os
import socket
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "clients", "python"))
import ballrig_wire as w  # noqa: E402

mode, port = sys.argv[1], int(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
# What queues while this process is descheduled on a loaded machine is
# kept (the kernel caps the request at net.core.rmem_max).
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
s.bind(("127.0.0.1", port))
s.settimeout(0.001)
print("ready", flush=True)
if mode == "chatty":
    line = b"x" * 1023 + b"\n"
    while True:
        os.write(2, line * 64)
due = []  # (time, seq, addr) of late answers
first = None
k = 0
while True:
    now = time.monotonic()
    while due and due[0][0] <= now:
        _, seq, addr = heapq.heappop(due)
        s.sendto(w.encode_prediction(w.Prediction(seq=seq, no_track=True)), addr)
    try:
        b, addr = s.recvfrom(2048)
    except socket.timeout:
        continue
    if first is None:
        first = now
    if mode == "die" and now - first > 1.0:
        sys.exit(3)
    try:
        d = w.decode(b)
    except w.WireError:
        continue
    if not isinstance(d, w.Detection) or mode == "silent":
        continue
    k += 1
    answer = w.encode_prediction(w.Prediction(seq=d.seq, no_track=True))
    if mode == "late":
        heapq.heappush(due, (now + 0.05, d.seq, addr))
    elif mode == "garbage":
        bad = [answer[:100], answer + b"\0", b"XXXX" + answer[4:],
               answer[:4] + b"\x07" + answer[5:], answer[:-1] + bytes([answer[-1] ^ 1])]
        s.sendto(bad[k % len(bad)], addr)
    elif mode == "unknown":
        s.sendto(w.encode_prediction(w.Prediction(seq=d.seq + 10**9, no_track=True)), addr)
    elif mode == "early":
        if k == 1:
            for ahead in range(1, 201):
                s.sendto(w.encode_prediction(w.Prediction(seq=d.seq + ahead, no_track=True)), addr)
        s.sendto(w.encode_prediction(w.Prediction(seq=d.seq + 1000, no_track=True)), addr)
        s.sendto(answer, addr)
    elif mode == "flood":
        for _ in range(20):
            s.sendto(answer, addr)
    else:
        s.sendto(answer, addr)
