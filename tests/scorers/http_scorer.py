#!/usr/bin/env python3
"""An `http` scorer for fragflow's tests, without RDKit: a SMILES scores len(smiles) / 50, at most 1.

    http_scorer.py LOG [--fail-first N] [--delay S] [--token T]

Listens on a free port of 127.0.0.1 and prints the port as its first stdout line. The first N
requests get HTTP 500; each request waits S seconds before its reply; with --token, a request
without `Authorization: Bearer T` gets HTTP 401. Every SMILES it replies for is appended to LOG
(before the reply is written), LOG.inflight holds the most requests it served at once, and
LOG.requests how many requests it has answered, whatever their code (also before the reply).
"""
import argparse
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

parser = argparse.ArgumentParser()
parser.add_argument("log")
parser.add_argument("--fail-first", type=int, default=0)
parser.add_argument("--delay", type=float, default=0.0)
parser.add_argument("--token")
args = parser.parse_args()
lock = threading.Lock()
state = {"requests": 0, "inflight": 0, "most": 0}


class Handler(BaseHTTPRequestHandler):
    def log_message(self, *_):
        pass

    def answer(self, code, body):
        data = json.dumps(body).encode()
        self.send_response(code)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def do_POST(self):
        with lock:
            state["requests"] += 1
            number = state["requests"]
            state["inflight"] += 1
            state["most"] = max(state["most"], state["inflight"])
        try:
            code, body = self.score(number)
        finally:
            # A request is in flight until its reply goes out: the client may send its next one
            # as soon as it has this reply.
            with lock:
                state["inflight"] -= 1
        # Logged before the reply goes out: a client holding its reply finds its SMILES here.
        with lock:
            if code == 200:
                with open(args.log, "a") as f:
                    f.write("".join(s + "\n" for s in self.smiles))
                with open(args.log + ".inflight", "w") as f:
                    f.write(str(state["most"]))
            with open(args.log + ".requests", "w") as f:
                f.write(str(number))
        self.answer(code, body)

    def score(self, number):
        request = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        self.smiles = request["smiles"]
        if args.token and self.headers.get("Authorization") != "Bearer " + args.token:
            return 401, {"error": "wrong or missing token"}
        if number <= args.fail_first:
            return 500, {"error": "warming up"}
        time.sleep(args.delay)
        return 200, {"id": request["id"], "scores": [min(1.0, len(s) / 50) for s in self.smiles]}


server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
print(server.server_address[1], flush=True)
server.serve_forever()
