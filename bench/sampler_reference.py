"""The paper code's sampler on fragflow's weights, for `fragflow parity sampler` (issue 36, item 5).

    python sampler_reference.py DIR [--threads 1]

DIR holds what `fragflow parity sampler` wrote: sampler.json (algo, decoupled, alpha, genconv_bias,
n, seed) and sampling_model.safetensors (a fragflow run's EMA sampling model). The paper code's
SEHFragTrainer is built as ../shared/reference/train_paper_code.py builds it, its sampling model gets
fragflow's weights, and n trajectories are drawn in batches of 64 with the call its data iterator
makes (`algo.create_training_data_from_own_samples`, no random actions, the conditioning encoding of
its constant temperature: zeros). A molecule is valid as the iterator decides: a legal trajectory
whose graph RDKit builds and the task accepts.

Prints one JSON object on stdout: {"torch", "pyg", "trajectories": [{"len", "frags", "first"
(kind, row, column of the first action), "stop" (the last action is Stop), "smiles" ("" if
invalid)}]}. The molecules are scored by fragflow, so both sides' rewards come from one proxy code.
"""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from paper_code_bridge import arguments, load_weights, paper_code_trainer

args = arguments()
import torch
import torch_geometric
from rdkit import Chem
from gflownet.envs.graph_building_env import GraphActionType

setting = json.load(open(os.path.join(args.dir, "sampler.json")))
trainer = paper_code_trainer(setting, "sampler_reference.py", seed=max(1, setting["seed"]))
model = trainer.sampling_model
load_weights(model, os.path.join(args.dir, "sampling_model.safetensors"))
model.eval()

out = []
while len(out) < setting["n"]:
    n = min(64, setting["n"] - len(out))
    cond = trainer.task.sample_conditional_information(n)["encoding"]
    with torch.no_grad():
        trajs = trainer.algo.create_training_data_from_own_samples(model, n, cond, random_action_prob=0.0)
    mols = [trainer.ctx.graph_to_mol(t["result"]) if t["is_valid"] else None for t in trajs]
    legal = [m for m in mols if m is not None]
    _, accepted = trainer.task.compute_flat_rewards(legal) if legal else (None, torch.zeros(0, dtype=torch.bool))
    accepted = iter(accepted.tolist())
    for t, m in zip(trajs, mols):
        valid = m is not None and next(accepted)
        g0, a0 = t["traj"][0]
        first = trainer.ctx.GraphAction_to_aidx(trainer.ctx.graph_to_Data(g0), a0)
        out.append({"len": len(t["traj"]), "frags": len(t["result"].nodes), "first": list(first),
                    "stop": t["traj"][-1][1].action is GraphActionType.Stop,
                    "smiles": Chem.MolToSmiles(m) if valid else ""})
    sys.stderr.write(f"sampler_reference.py: {len(out)} of {setting['n']} trajectories\n")

print(json.dumps({"torch": torch.__version__, "pyg": torch_geometric.__version__, "trajectories": out}))
