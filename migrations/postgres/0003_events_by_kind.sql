-- As migrations/sqlite/0003: the progress stream's index.
CREATE INDEX events_by_kind ON events (kind, id);
