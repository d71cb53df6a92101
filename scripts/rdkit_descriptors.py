"""Python RDKit's values of fragflow's built-in reward components, for tests/descriptors.rs.

Reads a JSONL file of molecules (a `smiles` field per line, e.g. shared/golden/seh_proxy_sample.jsonl)
and writes one JSON line per molecule with what RDKit's Python API computes for it: the descriptors
(MolWt, MolLogP, TPSA, NumHDonors, NumHAcceptors, NumRotatableBonds, RingCount), QED (QED.qed),
the synthetic-accessibility score (Contrib/SA_Score/sascorer.calculateScore), the largest Tanimoto
similarity to the targets below on Morgan radius 2 / 2048 bits and on RDKit's fingerprint, and
whether each SMARTS below matches. Run by scripts/rdkit-reference.sh in a throwaway environment;
its output is never committed.

    python rdkit_descriptors.py MOLECULES.jsonl OUT.jsonl
"""
import json
import os
import sys

from rdkit import Chem, DataStructs, RDConfig, rdBase
from rdkit.Chem import QED, AllChem, Crippen, Descriptors, rdMolDescriptors

sys.path.append(os.path.join(RDConfig.RDContribDir, "SA_Score"))
import sascorer  # noqa: E402  (RDKit ships it as a script directory, not a module)

# The targets and patterns the Rust test configures too (tests/descriptors.rs).
SIMILARITY_TARGETS = ["c1ccccc1C(=O)NO", "C1COCCN1", "c1ccc2[nH]ccc2c1"]
SMARTS = ["[#7]", "C(=O)[OX2H1,NX3]", "[F,Cl,Br,I]", "a:a:a"]


def main(molecules, out):
    targets = [Chem.MolFromSmiles(s) for s in SIMILARITY_TARGETS]
    morgan = lambda m: AllChem.GetMorganFingerprintAsBitVect(m, 2, nBits=2048)
    morgan_targets = [morgan(t) for t in targets]
    rdkit_targets = [Chem.RDKFingerprint(t) for t in targets]
    patterns = [Chem.MolFromSmarts(s) for s in SMARTS]
    with open(molecules) as f, open(out, "w") as w:
        for line in f:
            smiles = json.loads(line)["smiles"]
            mol = Chem.MolFromSmiles(smiles)
            record = {
                "smiles": smiles,
                "rdkit_version": rdBase.rdkitVersion,
                "mw": Descriptors.MolWt(mol),
                "logp": Crippen.MolLogP(mol),
                "tpsa": rdMolDescriptors.CalcTPSA(mol),
                "hbd": rdMolDescriptors.CalcNumHBD(mol),
                "hba": rdMolDescriptors.CalcNumHBA(mol),
                "rotatable_bonds": rdMolDescriptors.CalcNumRotatableBonds(mol),
                "rings": rdMolDescriptors.CalcNumRings(mol),
                "similarity_morgan": max(
                    DataStructs.TanimotoSimilarity(morgan(mol), t) for t in morgan_targets
                ),
                "similarity_rdkit": max(
                    DataStructs.TanimotoSimilarity(Chem.RDKFingerprint(mol), t) for t in rdkit_targets
                ),
                "matches": [mol.HasSubstructMatch(p) for p in patterns],
                # Both last: FindMolChiralCenters (inside sascorer) writes stereo flags on the molecule.
                "qed": QED.qed(mol),
                "sa": sascorer.calculateScore(mol),
            }
            w.write(json.dumps(record) + "\n")


if __name__ == "__main__":
    main(*sys.argv[1:3])
