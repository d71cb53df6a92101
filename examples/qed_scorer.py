#!/usr/bin/env python3
"""A fragflow `command` scorer: QED by RDKit (pip install rdkit), one JSON line per batch.

    [[component]]
    name = "qed"
    kind = "command"
    command = ["python3", "examples/qed_scorer.py"]

The protocol (README "External scorers"): a request {"id", "smiles": [...]} per line on stdin,
a reply {"id", "scores": [number or null], "errors": [message or null]} per line on stdout.
"""
import json
import sys

from rdkit import Chem, RDLogger
from rdkit.Chem import QED

RDLogger.DisableLog("rdApp.*")  # RDKit's warnings would go to stderr; stdout is for replies only
for line in sys.stdin:
    request = json.loads(line)
    mols = [Chem.MolFromSmiles(smiles) for smiles in request["smiles"]]
    scores = [QED.qed(mol) if mol is not None else None for mol in mols]
    errors = [None if mol is not None else "RDKit cannot read this SMILES" for mol in mols]
    print(json.dumps({"id": request["id"], "scores": scores, "errors": errors}), flush=True)
