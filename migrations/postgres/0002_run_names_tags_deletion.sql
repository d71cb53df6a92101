-- As migrations/sqlite/0002: a run's name and tags (a JSON array of strings).
ALTER TABLE runs ADD COLUMN name TEXT;
ALTER TABLE runs ADD COLUMN tags TEXT NOT NULL DEFAULT '[]';
CREATE INDEX jobs_by_status ON jobs (status, id);
ALTER TABLE runs ADD COLUMN deleting INTEGER NOT NULL DEFAULT 0;
