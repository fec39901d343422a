"""Independent Live Link Face receiver for crates/live/tests/python_receivers.rs.

Binds a UDP socket on 127.0.0.1:PORT (0: any free port), prints "ready PORT", decodes every
datagram with pylivelinkface's PyLiveLinkFace.decode (the reference decoder), and after
FRAMES packets or TIMEOUT seconds prints one JSON line: the decoded packets.

usage: livelink_receiver.py PORT FRAMES TIMEOUT
"""
import json
import socket
import sys
import time

from pylivelinkface import FaceBlendShape, PyLiveLinkFace


def main():
    port, frames, timeout = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.2)
    print("ready", sock.getsockname()[1], flush=True)
    packets = []
    errors = []
    deadline = time.monotonic() + timeout
    while len(packets) < frames and time.monotonic() < deadline:
        try:
            data, _ = sock.recvfrom(65536)
        except socket.timeout:
            continue
        try:
            ok, face = PyLiveLinkFace.decode(data)
        except Exception as e:  # report, do not crash: the Rust test asserts on it
            errors.append(repr(e))
            continue
        packets.append({
            "ok": ok,
            "bytes": len(data),
            "version": face._version,
            "uuid": face.uuid,
            "name": face.name,
            "frame": face._frames,
            "sub_frame": face._sub_frame,
            "fps": face.fps,
            "denominator": face._denominator,
            "values": list(face._blend_shapes),
        })
    print(json.dumps({
        "packets": packets,
        "errors": errors,
        "names": [s.name for s in FaceBlendShape],
        "timed_out": len(packets) < frames,
    }), flush=True)


if __name__ == "__main__":
    main()
