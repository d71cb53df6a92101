-- A run's optional name and free-form tags (a JSON array of strings), given when it is launched.
ALTER TABLE runs ADD COLUMN name TEXT;
ALTER TABLE runs ADD COLUMN tags TEXT NOT NULL DEFAULT '[]';
CREATE INDEX jobs_by_status ON jobs (status, id);
