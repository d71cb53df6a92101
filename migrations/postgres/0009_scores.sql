-- The score cache (crate::reward::cache): each external scorer's verdict on a molecule, under the
-- scorer's identity (the SHA-256 of its kind, command or URL and version) and the molecule's
-- canonical SMILES; `score` or `error` (a rejection), never both. A molecule is scored once per
-- scorer across runs, jobs and workers.
CREATE TABLE scores (
    scorer     TEXT NOT NULL,
    smiles     TEXT NOT NULL,
    score      DOUBLE PRECISION,
    error      TEXT,
    created_at TEXT NOT NULL,
    PRIMARY KEY (scorer, smiles)
);
