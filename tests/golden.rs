//! The environment and chemistry against the reference implementation's outputs (shared/golden).

mod common;

use fragflow::chem::Molecule;
use fragflow::env::{
    num_parents, temperature_factor_f32, ActionRecord, FragmentMdp, MoleculeBuilder, TreeRecord,
};
use fragflow::reward::{ProxyGraph, ATOM_FEATURES, NO_BOND};
use fragflow::train::{diverse_modes, Mode};
use serde_json::Value;

#[test]
fn every_golden_tree_assembles_to_its_smiles_and_replays() {
    let Some(dir) = common::golden_dir() else {
        return;
    };
    let mdp = FragmentMdp::bengio2021();
    let builder = MoleculeBuilder::new(mdp.library()).unwrap();
    let rows = common::read_jsonl(&dir, "seh_proxy_sample.jsonl");
    assert_eq!(rows.len(), 350);
    let mut replayed = 0;
    for row in &rows {
        let id = &row["id"];
        let tree: TreeRecord = serde_json::from_value(row.clone()).unwrap();
        let state = tree
            .to_state(&mdp)
            .unwrap_or_else(|e| panic!("row {id}: {e}"));
        let (mol, smiles) = builder.canonical_smiles(&state).unwrap();
        assert_eq!(smiles, row["smiles"].as_str().unwrap(), "row {id}");
        assert_eq!(
            mol.num_atoms() as u64,
            row["num_atoms"].as_u64().unwrap(),
            "row {id}"
        );
        let fp = Molecule::from_smiles(&smiles).unwrap().rdkit_fingerprint();
        assert_eq!(
            u64::from(fp.count_ones()),
            row["rdkfp_num_on_bits"].as_u64().unwrap(),
            "row {id}"
        );
        if let Value::Array(_) = &row["actions"] {
            let actions: Vec<ActionRecord> =
                serde_json::from_value(row["actions"].clone()).unwrap();
            let (_, last) = mdp
                .replay(&actions)
                .unwrap_or_else(|e| panic!("row {id}: {e}"));
            assert_eq!(
                last, state,
                "row {id}: replaying the actions gives another tree"
            );
            assert_eq!(TreeRecord::from_state(&mdp, &last), tree, "row {id}");
            replayed += 1;
        }
    }
    assert_eq!(replayed, 292);
}

#[test]
fn action_counts_temperatures_and_parents_match_the_reference() {
    let Some(dir) = common::golden_dir() else {
        return;
    };
    let mdp = FragmentMdp::bengio2021();
    let trees: Vec<Value> = common::read_jsonl(&dir, "seh_proxy_sample.jsonl")
        .into_iter()
        .filter(|r| r["actions"].is_array())
        .collect();
    let counts = common::read_jsonl(&dir, "action_counts_sample.jsonl");
    assert_eq!(counts.len(), trees.len());
    let mut checked = 0;
    for (tree, row) in trees.iter().zip(&counts) {
        let id = &row["id"];
        assert_eq!(&tree["id"], id);
        let actions: Vec<ActionRecord> = serde_json::from_value(tree["actions"].clone()).unwrap();
        let (states, _) = mdp.replay(&actions).unwrap();
        let n_actions = row["n_actions"].as_array().unwrap();
        let factors = row["temp_factor"].as_array().unwrap();
        let parents = row["n_parents"].as_array().unwrap();
        assert_eq!(n_actions.len(), states.len(), "row {id}");
        for (t, state) in states.iter().enumerate() {
            let expected = n_actions[t].as_u64().unwrap() as usize;
            assert_eq!(mdp.num_actions(state), expected, "row {id}, state {t}");
            assert_eq!(mdp.masks(state).count(), expected, "row {id}, state {t}");
            let factor = temperature_factor_f32(expected);
            assert_eq!(
                f64::from(factor),
                factors[t].as_f64().unwrap(),
                "row {id}, state {t}: temperature factor"
            );
            match parents[t].as_u64() {
                Some(p) => assert_eq!(num_parents(&states[t + 1]) as u64, p, "row {id}, state {t}"),
                None => assert_eq!(
                    t + 1,
                    states.len(),
                    "row {id}: only the Stop step has no parents"
                ),
            }
            checked += 1;
        }
    }
    assert!(checked > 4000, "{checked} states checked");
}

/// The greedy mode procedure of modes_sample.json (`train::diverse_modes`, behind `fragflow modes`):
/// candidates with reward ≥ threshold by reward descending (ties by id = input order), accepted when
/// their RDKit-fingerprint Tanimoto to every mode is < 0.7.
#[test]
fn fingerprints_and_tanimoto_reproduce_the_golden_modes() {
    let Some(dir) = common::golden_dir() else {
        return;
    };
    let mut rows = common::read_jsonl(&dir, "seh_proxy_sample.jsonl");
    rows.sort_by_key(|r| r["id"].as_u64().unwrap());
    let molecules: Vec<Mode> = rows
        .iter()
        .map(|r| Mode {
            smiles: r["smiles"].as_str().unwrap().to_owned(),
            reward: r["reward"].as_f64().unwrap(),
        })
        .collect();
    let id_of = |smiles: &str| {
        rows.iter().find(|r| r["smiles"] == smiles).unwrap()["id"]
            .as_u64()
            .unwrap()
    };
    let modes: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("modes_sample.json")).unwrap())
            .unwrap();
    let modes = modes["modes_on_this_sample"].as_object().unwrap();
    assert!(modes.len() >= 4);
    for (threshold, expected) in modes {
        let report = diverse_modes(&molecules, threshold.parse().unwrap(), 0.7).unwrap();
        assert_eq!(
            report.num_candidates as u64,
            expected["num_candidates"].as_u64().unwrap()
        );
        let ids: Vec<u64> = report.modes.iter().map(|m| id_of(&m.smiles)).collect();
        let expected: Vec<u64> = expected["mode_ids"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(ids, expected, "threshold {threshold}");
    }
}

/// RDKit's per-atom perception of assembled molecules (element, aromaticity, hybridisation, total H,
/// bond types) against the proxy input features of the reference (features_sample.jsonl).
/// RDKit's perception of assembled molecules, as the proxy sees it (all 71 feature columns and the
/// typed directed edges), against the reference's input features (features_sample.jsonl).
#[test]
fn atom_perception_of_assembled_molecules_matches_the_reference_features() {
    let Some(dir) = common::golden_dir() else {
        return;
    };
    let mdp = FragmentMdp::bengio2021();
    let builder = MoleculeBuilder::new(mdp.library()).unwrap();
    let trees = common::read_jsonl(&dir, "seh_proxy_sample.jsonl");
    let features = common::read_jsonl(&dir, "features_sample.jsonl");
    assert!(!features.is_empty());
    for row in &features {
        let id = &row["id"];
        let tree = trees.iter().find(|t| &t["id"] == id).unwrap();
        let tree: TreeRecord = serde_json::from_value(tree.clone()).unwrap();
        let mol = builder.molecule(&tree.to_state(&mdp).unwrap()).unwrap();
        let graph = ProxyGraph::from_molecule(&mol);
        let x = row["x_nonzero"].as_array().unwrap();
        assert_eq!(graph.num_atoms, x.len(), "row {id}");
        for (i, (features, cols)) in graph.x.chunks_exact(ATOM_FEATURES).zip(x).enumerate() {
            for (c, &value) in features.iter().enumerate() {
                let expected = cols
                    .get(c.to_string())
                    .and_then(Value::as_f64)
                    .unwrap_or(0.0);
                assert_eq!(f64::from(value), expected, "row {id} atom {i} column {c}");
            }
        }
        let index = row["edge_index"].as_array().unwrap();
        let classes = row["edge_attr_argmax"].as_array().unwrap();
        let expected: Vec<(u64, u64, i64)> = (0..classes.len())
            .map(|k| {
                (
                    index[0][k].as_u64().unwrap(),
                    index[1][k].as_u64().unwrap(),
                    classes[k].as_i64().unwrap(),
                )
            })
            .collect();
        // The golden argmax of an all-zero bond feature (the bondless self-loop) is −1.
        let got: Vec<(u64, u64, i64)> = graph
            .edges
            .iter()
            .map(|&(a, b, class)| {
                (
                    u64::from(a),
                    u64::from(b),
                    if class == NO_BOND {
                        -1
                    } else {
                        i64::from(class)
                    },
                )
            })
            .collect();
        assert_eq!(got, expected, "row {id}: bonds");
    }
}
