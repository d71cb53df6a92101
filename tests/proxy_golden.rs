//! The sEH proxy against the reference's outputs (shared/golden) and the spec's test vectors.

mod common;

use fragflow::chem::Molecule;
use fragflow::env::{FragmentMdp, MoleculeBuilder, TreeRecord};
use fragflow::reward::{flat_reward, ProxyGraph, SehProxy};
use tch::Device;

fn proxy(file: &str) -> Option<SehProxy> {
    let dir = common::proxy_dir()?;
    Some(SehProxy::load(&dir.join(file), Device::Cpu).unwrap())
}

#[test]
fn golden_proxy_values_from_smiles_and_from_trees() {
    let (Some(dir), Some(proxy)) = (
        common::golden_dir(),
        proxy("bengio2021flow_proxy.safetensors"),
    ) else {
        return;
    };
    let mdp = FragmentMdp::bengio2021();
    let builder = MoleculeBuilder::new(mdp.library()).unwrap();
    let rows = common::read_jsonl(&dir, "seh_proxy_sample.jsonl");
    let (mut from_smiles, mut from_trees, mut golden) = (Vec::new(), Vec::new(), Vec::new());
    for row in &rows {
        let smiles = row["smiles"].as_str().unwrap();
        from_smiles.push(ProxyGraph::from_molecule(
            &Molecule::from_smiles(smiles).unwrap(),
        ));
        let tree: TreeRecord = serde_json::from_value(row.clone()).unwrap();
        let mol = builder.molecule(&tree.to_state(&mdp).unwrap()).unwrap();
        from_trees.push(ProxyGraph::from_molecule(&mol));
        golden.push((
            row["proxy_raw"].as_f64().unwrap(),
            row["proxy_raw_from_smiles"].as_f64().unwrap(),
            row["reward"].as_f64().unwrap(),
        ));
    }
    let mut worst: f64 = 0.0;
    for chunk in 0..rows.len().div_ceil(64) {
        let range = chunk * 64..((chunk + 1) * 64).min(rows.len());
        let trees: Vec<&ProxyGraph> = from_trees[range.clone()].iter().collect();
        let smiles: Vec<&ProxyGraph> = from_smiles[range.clone()].iter().collect();
        let (yt, ys) = (proxy.predict(&trees), proxy.predict(&smiles));
        for (k, i) in range.enumerate() {
            let (g_tree, g_smiles, g_reward) = golden[i];
            let id = &rows[i]["id"];
            let d_tree = (f64::from(yt[k]) - g_tree).abs();
            let d_smiles = (f64::from(ys[k]) - g_smiles).abs();
            assert!(d_tree <= 1e-4, "row {id}: tree {} vs {g_tree}", yt[k]);
            assert!(d_smiles <= 1e-4, "row {id}: SMILES {} vs {g_smiles}", ys[k]);
            assert!(
                (f64::from(flat_reward(yt[k])) - g_reward).abs() <= 1e-5,
                "row {id}: reward"
            );
            worst = worst.max(d_tree).max(d_smiles);
        }
    }
    eprintln!(
        "largest |proxy - golden| over {} rows, tree and SMILES paths: {worst:.3e}",
        rows.len()
    );
}

#[test]
fn batched_and_single_scoring_agree() {
    let (Some(dir), Some(proxy)) = (
        common::golden_dir(),
        proxy("bengio2021flow_proxy.safetensors"),
    ) else {
        return;
    };
    let rows = common::read_jsonl(&dir, "seh_proxy_sample.jsonl");
    let graphs: Vec<ProxyGraph> = rows
        .iter()
        .take(128)
        .map(|r| {
            ProxyGraph::from_molecule(
                &Molecule::from_smiles(r["smiles"].as_str().unwrap()).unwrap(),
            )
        })
        .collect();
    let batched = proxy.predict(&graphs.iter().collect::<Vec<_>>());
    let mut worst: f32 = 0.0;
    for (g, b) in graphs.iter().zip(&batched) {
        let single = proxy.predict(&[g])[0];
        worst = worst.max((single - b).abs());
    }
    eprintln!(
        "largest |batched - single| over {} molecules: {worst:.3e}",
        graphs.len()
    );
    assert!(worst <= 1e-5, "{worst}");
}

#[test]
fn spec_test_vectors_and_the_original_pickle() {
    let (Some(from_safetensors), Some(from_pickle)) = (
        proxy("bengio2021flow_proxy.safetensors"),
        proxy("bengio2021flow_proxy.pkl.gz"),
    ) else {
        return;
    };
    let vectors = [
        ("OC1CCN(c2ccccc2)CC1", 2.63110),
        ("c1ccccc1", 0.92876),
        ("C", -0.41564),
        ("Br", -0.38507),
        ("CCO", 0.02731),
        ("C[NH3+]", 0.07022),
        ("O=C([O-])c1ccccc1", 1.38654),
        ("O=C(O)c1ccc(-c2ccccc2)cc1", 4.28515),
        ("CC(C)=Cc1cc(F)cc2ccccc12", 3.36503),
        ("CC(=O)C(C)(C)O", 0.21329),
        ("O=P(O)(O)C(F)(F)F", 0.55911),
    ];
    let graphs: Vec<ProxyGraph> = vectors
        .iter()
        .map(|(s, _)| ProxyGraph::from_molecule(&Molecule::from_smiles(s).unwrap()))
        .collect();
    let refs: Vec<&ProxyGraph> = graphs.iter().collect();
    let a = from_safetensors.predict(&refs);
    let b = from_pickle.predict(&refs);
    for (((smiles, expected), ya), yb) in vectors.iter().zip(&a).zip(&b) {
        assert!(
            (f64::from(*ya) - expected).abs() < 1e-4,
            "{smiles}: {ya} vs {expected}"
        );
        assert_eq!(
            ya, yb,
            "{smiles}: the pickle and safetensors weights differ"
        );
    }
}
