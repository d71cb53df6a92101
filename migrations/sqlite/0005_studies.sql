-- Studies launched in the service (or imported): the study file as JSON, and which runs are its
-- seeds of which group (the study's own group names, as `fragflow report` aggregates them).
CREATE TABLE studies (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    name        TEXT    NOT NULL,
    spec        TEXT    NOT NULL,
    created_at  TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
ALTER TABLE runs ADD COLUMN study_id INTEGER REFERENCES studies(id);
ALTER TABLE runs ADD COLUMN study_group TEXT;
CREATE INDEX runs_by_study ON runs (study_id, id);
