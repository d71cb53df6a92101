-- Training runs, their event log (what the SSE streams replay), and what the REST API queries.
CREATE TABLE runs (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    config      TEXT    NOT NULL,            -- the resolved TrainConfig, JSON
    status      TEXT    NOT NULL,            -- queued | running | finished | failed | stopped | interrupted
    step        INTEGER NOT NULL DEFAULT 0,  -- last step whose molecules are stored
    steps       INTEGER NOT NULL,
    dir         TEXT    NOT NULL,            -- run directory (checkpoints) under the data directory
    error       TEXT,
    created_at  TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    updated_at  TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

-- Every event of a run in order; `id` is the SSE event id. (run, kind, step, seq) makes re-running an
-- iteration after a crash (deterministic from its checkpoint) idempotent.
CREATE TABLE events (
    id      INTEGER PRIMARY KEY AUTOINCREMENT,
    run_id  INTEGER NOT NULL REFERENCES runs(id),
    kind    TEXT    NOT NULL,                -- metrics | molecule | mode | status
    step    INTEGER NOT NULL,
    seq     INTEGER NOT NULL,
    data    TEXT    NOT NULL,
    UNIQUE (run_id, kind, step, seq)
);
CREATE INDEX events_by_run ON events (run_id, id);

CREATE TABLE metrics (
    run_id  INTEGER NOT NULL REFERENCES runs(id),
    step    INTEGER NOT NULL,
    data    TEXT    NOT NULL,
    PRIMARY KEY (run_id, step)
);

CREATE TABLE molecules (
    run_id    INTEGER NOT NULL REFERENCES runs(id),
    step      INTEGER NOT NULL,
    seq       INTEGER NOT NULL,
    smiles    TEXT    NOT NULL,
    reward    REAL    NOT NULL,
    proxy_raw REAL,
    num_frags INTEGER NOT NULL,
    tree      TEXT    NOT NULL,
    PRIMARY KEY (run_id, step, seq)
);
CREATE INDEX molecules_by_reward ON molecules (run_id, reward DESC);

CREATE TABLE modes (
    run_id     INTEGER NOT NULL REFERENCES runs(id),
    threshold  REAL    NOT NULL,
    smiles     TEXT    NOT NULL,
    reward     REAL    NOT NULL,
    step       INTEGER NOT NULL,
    PRIMARY KEY (run_id, threshold, smiles)
);

CREATE TABLE jobs (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    kind        TEXT    NOT NULL,            -- score | evaluate
    input       TEXT    NOT NULL,            -- the request, JSON
    status      TEXT    NOT NULL,            -- queued | running | finished | failed
    total       INTEGER NOT NULL,
    error       TEXT,
    created_at  TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    updated_at  TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE TABLE job_results (
    job_id  INTEGER NOT NULL REFERENCES jobs(id),
    idx     INTEGER NOT NULL,
    data    TEXT    NOT NULL,
    PRIMARY KEY (job_id, idx)
);
