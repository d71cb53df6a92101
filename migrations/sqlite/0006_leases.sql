-- Who executes a run or job (a worker's or server's id) and until when (ms since the Unix epoch on
-- the database's clock), renewed by its heartbeat: a lease that runs out (a killed worker, a lost
-- machine) lets another process take the work over from its last checkpoint. And a stop asked of
-- a run that another process executes (that process sees it at its next heartbeat).
ALTER TABLE runs ADD COLUMN lease_owner TEXT;
ALTER TABLE runs ADD COLUMN lease_until INTEGER;
ALTER TABLE runs ADD COLUMN stop_requested INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN lease_owner TEXT;
ALTER TABLE jobs ADD COLUMN lease_until INTEGER;
CREATE INDEX runs_by_status ON runs (status, id);
