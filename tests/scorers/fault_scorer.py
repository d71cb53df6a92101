#!/usr/bin/env python3
"""A `command` scorer for fragflow's tests, without RDKit: a SMILES scores len(smiles) / 50, at most 1.

    fault_scorer.py LOG [FAULT STATE]

Every SMILES it replies for is appended to LOG before the reply is written, so that a test holding
the reply can count what was scored. FAULT happens once, on the second request, and STATE (a file
it creates) remembers that it happened, across restarts:
  kill     the process kills itself mid-batch (SIGKILL, no reply)
  hang     it sleeps instead of replying
  garbage  it writes a line that is not the protocol's
  reject   (every request) a SMILES with a nitrogen gets null and the error "nitrogen refused"
  slow     (every request) it takes 0.2 s before replying, so that a batch is always being scored
  crash    once LOG exists (a first batch was scored, by this process or an earlier one) and
           while STATE exists (the test's "bug"; removing it is the fix), it writes
           "fatal: model file missing" to stderr and exits 2
"""
import json
import os
import signal
import sys
import time

log = sys.argv[1]
fault = sys.argv[2] if len(sys.argv) > 2 else ""
state = sys.argv[3] if len(sys.argv) > 3 else None
requests = 0
for line in sys.stdin:
    request = json.loads(line)
    requests += 1
    if fault == "crash" and os.path.exists(log) and os.path.exists(state):
        sys.stderr.write("fatal: model file missing\n")
        sys.exit(2)
    if fault in ("kill", "hang", "garbage") and requests == 2 and not os.path.exists(state):
        open(state, "w").close()
        if fault == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        if fault == "hang":
            time.sleep(3600)
        print("not a reply", flush=True)
        continue
    if fault == "slow":
        time.sleep(0.2)
    smiles = request["smiles"]
    refused = [fault == "reject" and "N" in s for s in smiles]
    scores = [None if r else min(1.0, len(s) / 50) for s, r in zip(smiles, refused)]
    errors = ["nitrogen refused" if r else None for r in refused]
    with open(log, "a") as f:
        f.write("".join(s + "\n" for s, r in zip(smiles, refused) if not r))
    print(json.dumps({"id": request["id"], "scores": scores, "errors": errors}), flush=True)
