-- A run's molecules by SMILES, first sample first: the molecule view's tree and the component
-- values a mode shows (its run's first sample of it) are found without scanning the run.
CREATE INDEX molecules_by_smiles ON molecules (run_id, smiles, step, seq);
