"""The reference of `fragflow bench objective --vs-reference`: the same built-in components computed
with Python RDKit 2022.09 on the same molecules, on one thread, as a user of RDKit would call them
(the functions scripts/rdkit_descriptors.py checks fragflow against).

    python reference_objective.py --smiles FILE --seconds S

Prints a JSON object: molecules per second of parsing with canonical SMILES alone, of each
component with parsing, and of `qed+sa+mw` (the three together).
"""
import argparse
import json
import os
import sys
import time

from rdkit import Chem, DataStructs, RDConfig, RDLogger
from rdkit.Chem import QED, AllChem, Crippen, Descriptors, rdMolDescriptors

sys.path.append(os.path.join(RDConfig.RDContribDir, "SA_Score"))
import sascorer  # noqa: E402

RDLogger.DisableLog("rdApp.*")

# The same configuration as src/cli/bench_objective.rs.
TARGETS = [Chem.MolFromSmiles(s) for s in ["CC(=O)Oc1ccccc1C(=O)O", "c1ccc2[nH]ccc2c1"]]
TARGET_FPS = [AllChem.GetMorganFingerprintAsBitVect(m, 2, nBits=2048) for m in TARGETS]
REQUIRE = Chem.MolFromSmarts("[#7]")
FORBID = Chem.MolFromSmarts("[N+](=O)[O-]")


def similarity(m):
    fp = AllChem.GetMorganFingerprintAsBitVect(m, 2, nBits=2048)
    return max(DataStructs.TanimotoSimilarity(fp, t) for t in TARGET_FPS)


def substructure(m):
    return float(m.HasSubstructMatch(REQUIRE) and not m.HasSubstructMatch(FORBID))


COMPONENTS = {
    "qed": QED.qed,
    "sa": sascorer.calculateScore,
    "mw": Descriptors.MolWt,
    "logp": Crippen.MolLogP,
    "tpsa": rdMolDescriptors.CalcTPSA,
    "hbd": rdMolDescriptors.CalcNumHBD,
    "hba": rdMolDescriptors.CalcNumHBA,
    "rotatable_bonds": rdMolDescriptors.CalcNumRotatableBonds,
    "rings": rdMolDescriptors.CalcNumRings,
    "similarity": similarity,
    "substructure": substructure,
    "qed+sa+mw": lambda m: (QED.qed(m), sascorer.calculateScore(m), Descriptors.MolWt(m)),
}


def rate(smiles, seconds, work):
    for s in smiles:  # one untimed pass, as fragflow's bench does
        work(s)
    done, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for s in smiles:
            work(s)
        done += len(smiles)
    return done / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--smiles", required=True)
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args()
    smiles = open(args.smiles).read().split()
    sascorer.readFragmentScores()

    def parsed(s):
        m = Chem.MolFromSmiles(s)
        Chem.MolToSmiles(m)
        return m

    report = {"parse": rate(smiles, args.seconds, parsed)}
    for name, f in COMPONENTS.items():
        report[name] = rate(smiles, args.seconds, lambda s: f(parsed(s)))
    print(json.dumps(report))


if __name__ == "__main__":
    main()
