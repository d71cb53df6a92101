-- Each molecule's objective components, `{"<name>": {"raw": x, "value": y}}` as JSON text, for runs
-- with an objective of their own (crate::reward); NULL under the sEH task's.
ALTER TABLE molecules ADD COLUMN components TEXT;
