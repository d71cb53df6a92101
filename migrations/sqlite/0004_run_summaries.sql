-- What the comparison's final table needs of a finished run's molecules (a study's RunSummary as
-- JSON), computed once when first asked for; imported studies bring theirs (they have no molecules).
CREATE TABLE run_summaries (
    run_id  INTEGER PRIMARY KEY REFERENCES runs(id),
    step    INTEGER NOT NULL,
    data    TEXT    NOT NULL
);
