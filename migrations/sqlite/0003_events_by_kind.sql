-- The progress stream (GET /api/events) reads the status and metrics events of every run in id
-- order without scanning past the molecules, which are most of the table.
CREATE INDEX events_by_kind ON events (kind, id);
