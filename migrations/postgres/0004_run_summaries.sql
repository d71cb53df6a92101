-- As migrations/sqlite/0004.
CREATE TABLE run_summaries (
    run_id  BIGINT  PRIMARY KEY REFERENCES runs(id),
    step    BIGINT  NOT NULL,
    data    TEXT    NOT NULL
);
