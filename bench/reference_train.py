#!/usr/bin/env python3
"""Training iterations done the way the paper's reference does them, for `fragflow bench train --vs-reference`.

Written for fragflow (not copied from the reference), after shared/spec/policy-network.md and
objectives.md: the GraphTransformerGFN built from PyTorch Geometric's GENConv, TransformerConv,
add_self_loops(fill_value="mean") and graph LayerNorm; one torch_geometric `Data` per state and
`Batch.from_data_list`; GraphActionCategorical's masked log-softmax and Gumbel-max with scatter
reductions; eager PyTorch autograd, per-tensor gradient clipping, Adam with two groups, the EMA update.

It replays the batches fragflow sampled (given as JSON by fragflow), so both do the same work on the same
shapes: per iteration, sampling = one forward pass and one Gumbel-max draw per step over the unfinished
trajectories' states; reward = RDKit molecules from SMILES, proxy features, the sEH MPNN; batching = one
Data per state and the collated batch; learning = forward, loss, backward, clipping, Adam, EMA.
The per-state masks come precomputed from fragflow, so the reference's Python environment logic
(graph_to_Data's mask loops) is not timed: that favours the reference.

With --check, it also loads fragflow's initial weights and compares log-probabilities and log Z.
Prints one JSON object on stdout.
"""
import argparse
import copy
import json
import time

import torch
import torch.nn as nn
import torch_geometric.nn as gnn
from rdkit import Chem
from torch_geometric.data import Batch, Data
from torch_geometric.utils import add_self_loops, scatter

from reference_proxy import load_original, mol2graph

NUM_FRAGS, MAX_STEMS, D, HEADS, LAYERS, COND = 72, 6, 128, 2, 4, 32


def mlp(n_in, n_hid, n_out, n_layer):
    dims = [n_in] + [n_hid] * n_layer + [n_out]
    layers = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2:
            layers.append(nn.LeakyReLU())
    return nn.Sequential(*layers)


class GraphTransformer(nn.Module):
    def __init__(self, genconv_bias):
        super().__init__()
        self.x2h = mlp(NUM_FRAGS + 1, D, D, 2)
        self.e2h = mlp(2 * (MAX_STEMS + 1), D, D, 2)
        self.c2h = mlp(COND, D, D, 2)
        self.graph2emb = nn.ModuleList(sum([[
            gnn.GENConv(D, D, num_layers=1, aggr="add", norm=None, bias=genconv_bias),
            gnn.TransformerConv(2 * D, D, edge_dim=D, heads=HEADS),
            nn.Linear(HEADS * D, D),
            gnn.LayerNorm(D, affine=False),
            mlp(D, 4 * D, D, 1),
            gnn.LayerNorm(D, affine=False),
            nn.Linear(D, 2 * D),
        ] for _ in range(LAYERS)], []))

    def forward(self, g, cond):
        o, e, c = self.x2h(g.x), self.e2h(g.edge_attr), self.c2h(cond)
        n = g.x.shape[0]
        u, v = torch.arange(n), g.batch + n
        aug_edge_index = torch.cat([g.edge_index, torch.stack([u, v]), torch.stack([v, u])], 1)
        e_p = torch.zeros((2 * n, D))
        e_p[:, 0] = 1
        aug_edge_index, aug_e = add_self_loops(aug_edge_index, torch.cat([e, e_p], 0), "mean")
        aug_batch = torch.cat([g.batch, torch.arange(c.shape[0])], 0)
        o = torch.cat([o, c], 0)
        for i in range(LAYERS):
            gen, trans, linear, norm1, ff, norm2, cscale = self.graph2emb[7 * i:7 * i + 7]
            cs = cscale(c[aug_batch])
            h = norm1(o, aug_batch)
            a = gen(h, aug_edge_index, aug_e)
            t = linear(trans(torch.cat([h, a], 1), aug_edge_index, aug_e))
            o = o + t * cs[:, :D] + cs[:, D:]
            o = o + ff(norm2(o, aug_batch))
        b = c.shape[0]
        glob = torch.cat([gnn.global_mean_pool(o[:-b], g.batch), o[-b:]], 1)
        return o[:-b], glob


class GraphTransformerGFN(nn.Module):
    def __init__(self, genconv_bias=True):
        super().__init__()
        self.transf = GraphTransformer(genconv_bias)
        self.emb2stop = nn.Linear(2 * D, 1)
        self.emb2add_node = nn.Linear(D, NUM_FRAGS)
        self.emb2set_edge_attr = nn.Linear(2 * D, 2 * MAX_STEMS)
        self.emb2graph_out = nn.Linear(2 * D, 1)
        self.logZ = mlp(COND, 2 * D, 1, 2)

    def forward(self, g, cond):
        nodes, graphs = self.transf(g, cond)
        row, col = g.edge_index[:, ::2]
        edges = torch.cat([nodes[row], nodes[col]], 1)
        logits = [self.emb2stop(graphs), self.emb2add_node(nodes), self.emb2set_edge_attr(edges)]
        masks = [g.stop_mask, g.add_node_mask, g.set_edge_attr_mask]
        return [l * m + -1000 * (1 - m) for l, m in zip(logits, masks)], self.emb2graph_out(graphs)


class GraphActionCategorical:
    """The joint categorical of Stop / AddNode / SetEdgeAttr per graph, with per-graph temperature."""

    def __init__(self, g, logits, temperature):
        self.num_graphs = g.num_graphs
        self.batch = [torch.arange(g.num_graphs), g.batch, g.edge_batch]
        self.logits = [l / temperature[b, None] for l, b in zip(logits, self.batch)]

    def _graph_max(self, xs):
        return torch.stack([scatter(x.max(1).values, b, 0, self.num_graphs, "max")
                            for x, b in zip(xs, self.batch) if x.shape[0] > 0]).max(0).values

    def log_softmax(self):
        maxl = self._graph_max(self.logits)
        corr = [x - maxl[b, None] for x, b in zip(self.logits, self.batch)]
        exp = [x.exp().clamp(min=1e-38) for x in corr]
        log_z = sum(scatter(x.sum(1), b, 0, self.num_graphs, "sum") for x, b in zip(exp, self.batch)).log()
        return [x - log_z[b, None] for x, b in zip(corr, self.batch)]

    def sample(self):
        gumbel = [x - (-torch.rand(x.shape).log()).log() for x in self.logits]
        best = self._graph_max(gumbel)
        picks = []
        for t, (x, b) in enumerate(zip(gumbel, self.batch)):
            if x.shape[0] == 0:
                continue
            hit = (x == best[b, None]).nonzero()
            picks.append(torch.stack([torch.full((hit.shape[0],), t), b[hit[:, 0]], hit[:, 0], hit[:, 1]], 1))
        return torch.cat(picks)

    def log_prob(self, flat_index):
        return torch.cat([x.flatten() for x in self.log_softmax()])[flat_index]


def state_data(state):
    """One state as the reference's graph_to_Data builds it (masks given)."""
    frags, edges = state["frags"], state["edges"]
    n = max(1, len(frags))
    x = torch.zeros((n, NUM_FRAGS + 1))
    if frags:
        x[torch.arange(len(frags)), torch.tensor(frags)] = 1
    else:
        x[0, NUM_FRAGS] = 1
    edge_index = torch.zeros((2, 2 * len(edges)), dtype=torch.long)
    edge_attr = torch.zeros((2 * len(edges), 2 * (MAX_STEMS + 1)))
    for i, (a, b, sa, sb) in enumerate(edges):
        edge_index[:, 2 * i] = torch.tensor([a, b])
        edge_index[:, 2 * i + 1] = torch.tensor([b, a])
        edge_attr[2 * i, sa + 1] = edge_attr[2 * i, MAX_STEMS + 1 + sb + 1] = 1
        edge_attr[2 * i + 1, sb + 1] = edge_attr[2 * i + 1, MAX_STEMS + 1 + sa + 1] = 1
    return Data(x=x, edge_index=edge_index, edge_attr=edge_attr,
                stop_mask=torch.tensor([[float(state["stop"])]]),
                add_node_mask=torch.tensor(state["add_node"], dtype=torch.float).view(n, NUM_FRAGS),
                set_edge_attr_mask=torch.tensor(state["set_edge_attr"], dtype=torch.float).view(-1, 2 * MAX_STEMS))


def collate(datas):
    g = Batch.from_data_list(datas)
    g.edge_batch = g.batch[g.edge_index[0, ::2]]
    counts = torch.bincount(g.edge_batch, minlength=g.num_graphs)
    g.edge_ptr = torch.cat([torch.zeros(1, dtype=torch.long), counts.cumsum(0)])
    return g


def temperatures(states, decoupled):
    # The reference's float32 recipe: T = 1 / max(1, ln |A(s)|).
    n = torch.tensor([float(s["num_actions"]) for s in states])
    return 1 / n.log().clamp(min=1) if decoupled else torch.ones(len(states))


def flat_indices(g, actions):
    """Index of each (type, row, col) in the concatenation of the flattened logits."""
    n_nodes = g.x.shape[0]
    offsets = [0, g.num_graphs, g.num_graphs + n_nodes * NUM_FRAGS]
    widths = [1, NUM_FRAGS, 2 * MAX_STEMS]
    out = []
    for b, (t, row, col) in enumerate(actions):
        base = [b, int(g.ptr[b]), int(g.edge_ptr[b])][t]
        out.append(offsets[t] + (base + row) * widths[t] + col)
    return torch.tensor(out)


def loss_fn(args, model, g, trajs, actions, decoupled):
    cond = torch.zeros((g.num_graphs, COND))
    logits, _ = model(g, cond)
    states = [s for t in trajs for s in t["states"]]
    cat = GraphActionCategorical(g, logits, temperatures(states, decoupled))
    log_p = cat.log_prob(flat_indices(g, actions))
    traj_of = torch.cat([torch.full((len(t["actions"]),), k) for k, t in enumerate(trajs)])
    first = torch.tensor([0] + [len(t["actions"]) for t in trajs[:-1]]).cumsum(0)
    log_z = model.logZ(cond)[first, 0]
    log_r = torch.tensor([t["log_reward"] for t in trajs])
    if args["algo"] == "tb":
        log_pb = torch.tensor([x for t in trajs for x in t["log_pb"]])
        path = scatter(log_p - log_pb, traj_of, 0, len(trajs), "sum")
        return (log_z + path - log_r.clamp(min=-75)).pow(2).mean()
    soft = log_p * temperatures(states, decoupled)
    path = scatter(soft, traj_of, 0, len(trajs), "sum")
    return (log_z + path - log_r / args["alpha"]).pow(2).mean()


def iteration(args, model, sampling_model, opt, proxy, it):
    trajs = it["trajectories"]
    decoupled = args["decoupled"]
    times = {}
    t0 = time.perf_counter()
    # Sampling: one batched forward pass and draw per step over the unfinished trajectories.
    with torch.no_grad():
        for step in range(max(len(t["actions"]) for t in trajs)):
            states = [t["states"][step] for t in trajs if len(t["actions"]) > step]
            g = collate([state_data(s) for s in states])
            logits, _ = sampling_model(g, torch.zeros((g.num_graphs, COND)))
            GraphActionCategorical(g, logits, temperatures(states, decoupled)).sample()
    t1 = time.perf_counter()
    with torch.no_grad():
        mols = [Chem.MolFromSmiles(t["smiles"]) for t in trajs if t["smiles"]]
        y = proxy(Batch.from_data_list([mol2graph(m) for m in mols]))
        (y / 8).clamp(1e-4, 100)
    t2 = time.perf_counter()
    g = collate([state_data(s) for t in trajs for s in t["states"]])
    actions = [a for t in trajs for a in t["actions"]]
    t3 = time.perf_counter()
    loss = loss_fn(args, model, g, trajs, actions, decoupled)
    opt.zero_grad()
    loss.backward()
    for p in model.parameters():
        torch.nn.utils.clip_grad_norm_(p, 10.0)
    opt.step()
    with torch.no_grad():
        for a, b in zip(model.parameters(), sampling_model.parameters()):
            b.mul_(0.99).add_(a * 0.01)
    t4 = time.perf_counter()
    times.update(sample_s=t1 - t0, reward_s=t2 - t1, batching_s=t3 - t2, learn_s=t4 - t3,
                 states=len(actions), loss=float(loss))
    return times


def fragflow_names():
    """Our parameter names -> this model's (for --check)."""
    names = {}
    seq = {0: 0, 1: 2, 2: 4}
    for ours, theirs in [("x_mlp", "transf.x2h"), ("e_mlp", "transf.e2h"), ("c_mlp", "transf.c2h"),
                         ("log_z", "logZ")]:
        for i, j in seq.items():
            for w in ("weight", "bias"):
                names[f"{ours}.{i}.{w}"] = f"{theirs}.{j}.{w}"
    for l in range(LAYERS):
        p, base = f"layers.{l}", 7 * l
        pairs = [("gen", f"{base}.mlp.0"), ("q", f"{base + 1}.lin_query"), ("k", f"{base + 1}.lin_key"),
                 ("v", f"{base + 1}.lin_value"), ("skip", f"{base + 1}.lin_skip"),
                 ("edge", f"{base + 1}.lin_edge"), ("out", f"{base + 2}"), ("ff.0", f"{base + 4}.0"),
                 ("ff.1", f"{base + 4}.2"), ("film", f"{base + 6}")]
        for ours, theirs in pairs:
            for w in ("weight", "bias"):
                names[f"{p}.{ours}.{w}"] = f"transf.graph2emb.{theirs}.{w}"
    for ours, theirs in [("stop", "emb2stop"), ("add_node", "emb2add_node"),
                         ("set_edge_attr", "emb2set_edge_attr"), ("graph_out", "emb2graph_out")]:
        for w in ("weight", "bias"):
            names[f"{ours}.{w}"] = f"{theirs}.{w}"
    return names


def check(model, dump):
    from safetensors.torch import load_file
    ours = load_file(dump["check"]["weights"])
    names = fragflow_names()
    state = {names[k]: v for k, v in ours.items()}
    model.load_state_dict(state, strict=True)
    trajs = dump["iterations"][0]["trajectories"]
    g = collate([state_data(s) for t in trajs for s in t["states"]])
    actions = [a for t in trajs for a in t["actions"]]
    states = [s for t in trajs for s in t["states"]]
    with torch.no_grad():
        logits, _ = model(g, torch.zeros((g.num_graphs, COND)))
        cat = GraphActionCategorical(g, logits, temperatures(states, dump["decoupled"]))
        log_p = cat.log_prob(flat_indices(g, actions))
        log_z = model.logZ(torch.zeros((1, COND)))[0, 0]
    theirs = torch.tensor(dump["check"]["log_probs"])
    return {"states": len(actions), "max_abs_log_prob_diff": float((log_p - theirs).abs().max()),
            "log_z_diff": float((log_z - dump["check"]["log_z"]).abs())}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batches", required=True, help="fragflow's JSON dump of the sampled batches")
    ap.add_argument("--proxy", required=True, help="the original proxy weights (best_params.pkl.gz)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=1)
    args_ = ap.parse_args()
    torch.set_num_threads(args_.threads)
    torch.manual_seed(0)
    dump = json.load(open(args_.batches))
    model = GraphTransformerGFN(dump.get("genconv_bias", True))
    out = {"torch": torch.__version__, "threads": args_.threads}
    if "check" in dump:
        out["check"] = check(model, dump)
    sampling_model = copy.deepcopy(model)
    z_params = list(model.logZ.parameters())
    z_ids = {id(p) for p in z_params}
    opt = torch.optim.Adam([
        {"params": [p for p in model.parameters() if id(p) not in z_ids], "lr": 1e-4, "weight_decay": 1e-8},
        {"params": z_params, "lr": 1e-4, "weight_decay": 0.0}])
    proxy = load_original(args_.proxy)
    its = dump["iterations"]
    for it in its[:args_.warmup]:
        iteration(dump, model, sampling_model, opt, proxy, it)
    out["iterations"] = [iteration(dump, model, sampling_model, opt, proxy, it) for it in its]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
