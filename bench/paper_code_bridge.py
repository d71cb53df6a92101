"""fragflow's weights and trajectories as the paper code's objects, for the parity checks
(`fragflow parity ...`, issue 36) that run in the paper code's own environment
(../shared/reference/setup.sh) and use its modules unchanged.

Written for fragflow: nothing here is the paper's code. The name map follows the two networks'
layouts (src/models/graph_transformer.rs; the paper code's GraphTransformerGFN, whose `graph2emb`
is a flat list of 7 modules per layer), and the trajectory conversion follows the paper code's
sampler (gflownet/algo/graph_sampling.py): P_B(s_t | s_t+1) = 1 / max(#backward transitions, 1)
after a node or edge action, 1 after Stop.
"""
import argparse
import contextlib
import math
import os
import sys
import tempfile

# torch is imported by the functions, after `arguments` has set its thread count.

NUM_EMB = 128


def parameter_names():
    """fragflow's parameter name -> the paper code's state_dict name."""
    m = {}
    # fragflow's MLPs are Linear, activation, Linear, activation, Linear: its 0, 1, 2 are the
    # paper code's Sequential entries 0, 2, 4.
    sequential = {0: 0, 1: 2, 2: 4}
    for ours, theirs in [("x_mlp", "transf.x2h"), ("e_mlp", "transf.e2h"), ("c_mlp", "transf.c2h"),
                         ("log_z", "logZ")]:
        for i, j in sequential.items():
            for w in ("weight", "bias"):
                m[f"{ours}.{i}.{w}"] = f"{theirs}.{j}.{w}"
    # Per layer the paper code has [GENConv, TransformerConv, Linear, LayerNorm, FF, LayerNorm, FiLM].
    for layer in range(4):
        ours_prefix, base = f"layers.{layer}", 7 * layer
        for ours, theirs in [("gen", f"{base}.mlp.0"), ("q", f"{base + 1}.lin_query"),
                             ("k", f"{base + 1}.lin_key"), ("v", f"{base + 1}.lin_value"),
                             ("skip", f"{base + 1}.lin_skip"), ("edge", f"{base + 1}.lin_edge"),
                             ("out", f"{base + 2}"), ("ff.0", f"{base + 4}.0"), ("ff.1", f"{base + 4}.2"),
                             ("film", f"{base + 6}")]:
            for w in ("weight", "bias"):
                m[f"{ours_prefix}.{ours}.{w}"] = f"transf.graph2emb.{theirs}.{w}"
    for ours, theirs in [("stop", "mlps.stop.0"), ("add_node", "mlps.add_node.0"),
                         ("set_edge_attr", "mlps.set_edge_attr.0"), ("graph_out", "emb2graph_out.0")]:
        for w in ("weight", "bias"):
            m[f"{ours}.{w}"] = f"{theirs}.{w}"
    return m


NAMES = parameter_names()


def arguments():
    """The scripts' command line, DIR [--threads 1], with torch's threads set before it is loaded."""
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[k] = str(args.threads)
    import torch
    torch.set_num_threads(args.threads)
    return args


def paper_code_hps(algo, alpha, decoupled, seed, workers, log_dir, steps=None):
    """SEHFragTrainer's hyperparameters as ../shared/reference/train_paper_code.py sets them: batches
    of 64, no validation, `workers` data-loader workers, and for TSQL (the paper's soft Q-learning)
    alpha, the decoupled entropy and one-step targets; everything else is the trainer's default."""
    hps = {"log_dir": log_dir, "validate_every": 0, "num_data_loader_workers": workers,
           "global_batch_size": 64, "algo": algo, "seed": seed}
    if steps is not None:
        hps["num_training_steps"] = steps
    if algo == "TSQL":
        hps.update({"sql_alpha": alpha, "decoupled_entropy": decoupled, "nstep": 1})
    return hps


def paper_code_trainer(setting, script, seed=1):
    """The paper code's SEHFragTrainer as ../shared/reference/train_paper_code.py builds it (0
    data-loader workers, batches of 64) for fragflow's `setting` (its lockstep.json or sampler.json:
    algo tb or pcl, decoupled, alpha, genconv_bias), with GENConv's bias put back when fragflow's
    network has it. `script` names the caller in errors; stdout is kept for the caller's report."""
    import torch
    from gflownet.tasks.seh_frag import SEHFragTrainer
    paper_algo = {"tb": "TB", "pcl": "TSQL"}.get(setting["algo"])
    if paper_algo is None:
        sys.exit(f"{script}: the paper code has no counterpart of fragflow's {setting['algo']}")
    hps = paper_code_hps(paper_algo, setting["alpha"], setting["decoupled"], seed, workers=0,
                         log_dir=tempfile.mkdtemp(prefix="paper-code-log-"))
    # The trainer prints its hyperparameters.
    with contextlib.redirect_stdout(sys.stderr):
        trainer = SEHFragTrainer(hps, torch.device("cpu"))
    if setting["genconv_bias"]:
        give_genconv_bias(trainer.model)
        give_genconv_bias(trainer.sampling_model)
        trainer.setup_optim()  # over the replaced Linear's parameters
    return trainer


def give_genconv_bias(model):
    """PyG 2.3.1's GENConv MLP has no bias; fragflow's `genconv_bias = true` network (PyG 2.0.3's) has
    one. This puts a biased Linear in its place (the forward code is unchanged)."""
    from torch_geometric.nn.dense.linear import Linear
    for layer in range(4):
        model.transf.graph2emb[7 * layer].mlp[0] = Linear(NUM_EMB, NUM_EMB, bias=True)


def mapped(weights):
    """fragflow's weights (a safetensors dict) under the paper code's names."""
    return {NAMES[k]: v for k, v in weights.items()}


def load_weights(model, path):
    """Loads a fragflow safetensors file into the paper code's model, every tensor or none."""
    from safetensors.torch import load_file
    model.load_state_dict(mapped(load_file(path)), strict=True)


def to_graph(state):
    """A fragflow state (fragments, edges u, v, stem of u, stem of v with -1 unset) as a `Graph`."""
    from gflownet.envs.graph_building_env import Graph
    g = Graph()
    for i, f in enumerate(state["frags"]):
        g.add_node(i, v=f)
    for a, b, sa, sb in state["edges"]:
        g.add_edge(a, b)
        if sa >= 0:
            g.edges[a, b][f"{a}_attach"] = sa
        if sb >= 0:
            g.edges[a, b][f"{b}_attach"] = sb
    return g


def same_graph(g, h):
    if list(g.nodes) != list(h.nodes) or any(g.nodes[n]["v"] != h.nodes[n]["v"] for n in g.nodes):
        return False
    if sorted(map(tuple, map(sorted, g.edges))) != sorted(map(tuple, map(sorted, h.edges))):
        return False
    return all(dict(g.edges[e]) == dict(h.edges[e]) for e in g.edges)


def to_trajectory(ctx, env, t):
    """One of fragflow's trajectories as the paper code's sampler returns it ("traj", "bck_logprobs",
    "is_valid", "result"), and the number of steps whose transition the paper code's environment
    does not take to fragflow's next state (0 unless the two environments differ)."""
    import torch
    from gflownet.envs.graph_building_env import GraphActionType
    graphs = [to_graph(s) for s in t["states"]]
    steps, bck, mismatches, result = [], [], 0, None
    for k, (g, action) in enumerate(zip(graphs, t["actions"])):
        ga = ctx.aidx_to_GraphAction(ctx.graph_to_Data(g), tuple(action))
        steps.append((g, ga))
        if ga.action is GraphActionType.Stop:
            bck.append(0.0)
            result = g
        else:
            gp = env.step(g, ga)
            following = graphs[k + 1] if k + 1 < len(graphs) else None
            mismatches += following is None or not same_graph(gp, following)
            bck.append(math.log(1 / max(env.count_backward_transitions(gp, check_idempotent=False), 1)))
            result = gp
    return ({"traj": steps, "bck_logprobs": torch.tensor(bck), "is_valid": bool(t["smiles"]),
             "result": result}, mismatches)
