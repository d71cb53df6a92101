-- A run's optional name and free-form tags (a JSON array of strings), given when it is launched.
ALTER TABLE runs ADD COLUMN name TEXT;
ALTER TABLE runs ADD COLUMN tags TEXT NOT NULL DEFAULT '[]';
CREATE INDEX jobs_by_status ON jobs (status, id);
-- 1 once a user asked to delete the run while it was training: it is hidden, and deleted (rows,
-- then directory) when its thread stops, or at the next start if the process died first.
ALTER TABLE runs ADD COLUMN deleting INTEGER NOT NULL DEFAULT 0;
