"""Independent VMC protocol receiver for crates/live/tests/python_receivers.rs.

A python-osc BlockingOSCUDPServer on 127.0.0.1:PORT (0: any free port) records every OSC
message (python-osc unpacks the bundles), prints "ready PORT", and after FRAMES /VMC/Ext/T
messages (one per frame) or TIMEOUT seconds prints one JSON line: every message in arrival
order as [address, args...], the number of datagrams, and the 52 ARKit names of
pylivelinkface (when installed) for the Perfect Sync spelling check.

usage: vmc_receiver.py PORT FRAMES TIMEOUT
"""
import json
import sys
import time

from pythonosc import dispatcher, osc_server


def main():
    port, frames, timeout = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    messages = []
    state = {"t": 0, "datagrams": 0}

    def record(address, *args):
        messages.append([address, *args])
        if address == "/VMC/Ext/T":
            state["t"] += 1

    d = dispatcher.Dispatcher()
    d.set_default_handler(record)

    class Server(osc_server.BlockingOSCUDPServer):
        def verify_request(self, request, client_address):
            state["datagrams"] += 1
            return True

    server = Server(("127.0.0.1", port), d)
    server.timeout = 0.2
    print("ready", server.server_address[1], flush=True)
    deadline = time.monotonic() + timeout
    while state["t"] < frames and time.monotonic() < deadline:
        server.handle_request()
    server.server_close()
    try:
        from pylivelinkface import FaceBlendShape
        arkit = [s.name for s in FaceBlendShape][:52]
    except ImportError:
        arkit = None
    print(json.dumps({
        "messages": messages,
        "datagrams": state["datagrams"],
        "arkit_names": arkit,
        "timed_out": state["t"] < frames,
    }), flush=True)


if __name__ == "__main__":
    main()
