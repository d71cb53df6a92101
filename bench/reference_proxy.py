#!/usr/bin/env python3
"""The sEH proxy scored the way the paper's reference does it, for `fragflow bench proxy --vs-reference`.

Written for fragflow (not copied from the reference): RDKit featurisation per atom in Python, a PyTorch
Geometric batch, and the reference's MPNNet (NNConv with its edge network run on every edge at every
step, GRU, Set2Set), weights loaded from the original pickle as the reference's load_original_model does
(root weight copied untransposed into NNConv's Linear). Prints one JSON object on stdout.
"""
import argparse
import gzip
import json
import pickle
import time

import numpy as np
import torch
import torch.nn as nn
from rdkit import Chem
from rdkit.Chem.rdchem import BondType, HybridizationType
from torch_geometric.data import Batch, Data
from torch_geometric.nn import NNConv, Set2Set

ELEMENTS = {"H": 0, "C": 1, "N": 2, "O": 3, "F": 4}
BONDS = {BondType.SINGLE: 0, BondType.DOUBLE: 1, BondType.TRIPLE: 2, BondType.AROMATIC: 3}
HYBRID = {HybridizationType.SP: 10, HybridizationType.SP2: 11, HybridizationType.SP3: 12}


def mol2graph(mol):
    x = np.zeros((mol.GetNumAtoms(), 71), dtype=np.float32)
    for i, atom in enumerate(mol.GetAtoms()):
        x[i, ELEMENTS.get(atom.GetSymbol(), 5)] = 1
        x[i, 9] = atom.GetIsAromatic()
        if atom.GetHybridization() in HYBRID:
            x[i, HYBRID[atom.GetHybridization()]] = 1
        x[i, 13] = atom.GetTotalNumHs(includeNeighbors=True)
        z = atom.GetAtomicNum()
        if 1 <= z <= 56:
            x[i, 13 + z] = 1
    edges, attrs = [], []
    for bond in mol.GetBonds():
        a, b = bond.GetBeginAtomIdx(), bond.GetEndAtomIdx()
        one_hot = np.zeros(4, dtype=np.float32)
        one_hot[BONDS.get(bond.GetBondType(), 0)] = 1
        edges += [(a, b), (b, a)]
        attrs += [one_hot, one_hot]
    if edges:
        order = sorted(range(len(edges)), key=lambda k: edges[k])
        edge_index = torch.tensor([edges[k] for k in order], dtype=torch.long).t().contiguous()
        edge_attr = torch.tensor(np.array([attrs[k] for k in order]))
    else:
        edge_index = torch.zeros((2, 1), dtype=torch.long)
        edge_attr = torch.zeros((1, 4))
    return Data(x=torch.tensor(x), edge_index=edge_index, edge_attr=edge_attr)


class MPNNet(nn.Module):
    def __init__(self, dim=64, steps=12):
        super().__init__()
        self.lin0 = nn.Linear(71, dim)
        edge_net = nn.Sequential(nn.Linear(4, 128), nn.LeakyReLU(), nn.Linear(128, dim * dim))
        self.conv = NNConv(dim, dim, edge_net, aggr="mean")
        self.gru = nn.GRU(dim, dim)
        self.set2set = Set2Set(dim, processing_steps=3)
        self.lin3 = nn.Linear(2 * dim, 1)
        self.act = nn.LeakyReLU()
        self.steps = steps

    def forward(self, data):
        out = self.act(self.lin0(data.x))
        h = out.unsqueeze(0)
        for _ in range(self.steps):
            m = self.act(self.conv(out, data.edge_index, data.edge_attr))
            out, h = self.gru(m.unsqueeze(0), h)
            out = out.squeeze(0)
        return self.lin3(self.set2set(out, data.batch)).view(-1)


def load_original(path):
    with gzip.open(path) as f:
        params = pickle.load(f)
    model = MPNNet()
    names = ["lin0.weight", "lin0.bias", "conv.lin.weight", "conv.bias", "conv.nn.0.weight", "conv.nn.0.bias",
             "conv.nn.2.weight", "conv.nn.2.bias", "gru.weight_ih_l0", "gru.weight_hh_l0", "gru.bias_ih_l0",
             "gru.bias_hh_l0", None, None, None, None, "set2set.lstm.weight_ih_l0",
             "set2set.lstm.weight_hh_l0", "set2set.lstm.bias_ih_l0", "set2set.lstm.bias_hh_l0",
             "lin3.weight", "lin3.bias"]
    state = {name: torch.tensor(p) for name, p in zip(names, params) if name is not None}
    model.load_state_dict(state, strict=True)
    return model.eval()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", required=True)
    ap.add_argument("--smiles", required=True, help="one SMILES per line")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--predictions", help="write the first pass's outputs here (JSON list)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_original(args.weights)
    smiles = [line.split()[0] for line in open(args.smiles) if line.strip()]
    batches = [smiles[i:i + args.batch] for i in range(0, len(smiles), args.batch)]

    def score(batch):
        data = Batch.from_data_list([mol2graph(Chem.MolFromSmiles(s)) for s in batch])
        with torch.no_grad():
            return model(data)

    if args.predictions:
        with open(args.predictions, "w") as f:
            json.dump([float(y) for b in batches for y in score(b)], f)
    done, featurise, start = 0, 0.0, time.perf_counter()
    while time.perf_counter() - start < args.seconds:
        for b in batches:
            t0 = time.perf_counter()
            data = Batch.from_data_list([mol2graph(Chem.MolFromSmiles(s)) for s in b])
            featurise += time.perf_counter() - t0
            with torch.no_grad():
                model(data)
            done += len(b)
    elapsed = time.perf_counter() - start
    print(json.dumps({"molecules_per_s": done / elapsed, "featurisation_share": featurise / elapsed,
                      "molecules": done, "threads": args.threads, "torch": torch.__version__}))


if __name__ == "__main__":
    main()
