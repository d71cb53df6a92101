//! The built-in reward components against Python RDKit 2022.09 (issue 39): every molecule of
//! shared/golden/seh_proxy_sample.jsonl scored through an objective with one component per kind,
//! each raw value compared with what scripts/rdkit_descriptors.py computed with RDKit's own Python
//! functions (Descriptors.MolWt, Crippen.MolLogP, rdMolDescriptors.CalcTPSA, ..., QED.qed and the
//! Contrib sascorer): within 1e-6 relative, QED and SA within 1e-4.

mod common;

use fragflow::reward::{score_smiles, InputBounds, Objective, ObjectiveConfig};
use serde_json::Value;

/// The targets and patterns of scripts/rdkit_descriptors.py.
const SIMILARITY_TARGETS: [&str; 3] = ["c1ccccc1C(=O)NO", "C1COCCN1", "c1ccc2[nH]ccc2c1"];
const SMARTS: [&str; 4] = ["[#7]", "C(=O)[OX2H1,NX3]", "[F,Cl,Br,I]", "a:a:a"];
const DESCRIPTORS: [&str; 7] = [
    "mw",
    "logp",
    "tpsa",
    "hbd",
    "hba",
    "rotatable_bonds",
    "rings",
];

fn objective() -> Objective {
    let mut text = String::from("combine = \"sum\"\n");
    for kind in DESCRIPTORS {
        text += &format!("[[component]]\nname = \"{kind}\"\nkind = \"{kind}\"\n");
    }
    let targets = serde_json::to_string(&SIMILARITY_TARGETS).unwrap();
    for kind in ["qed", "sa"] {
        text += &format!("[[component]]\nname = \"{kind}\"\nkind = \"{kind}\"\n");
    }
    for fingerprint in ["morgan", "rdkit"] {
        text += &format!(
            "[[component]]\nname = \"similarity_{fingerprint}\"\nkind = \"similarity\"\n\
             smiles = {targets}\nfingerprint = \"{fingerprint}\"\n"
        );
    }
    for (k, smarts) in SMARTS.iter().enumerate() {
        text += &format!(
            "[[component]]\nname = \"match{k}\"\nkind = \"substructure\"\nrequire = [{:?}]\n",
            smarts
        );
    }
    Objective::new(ObjectiveConfig::from_toml(&text).unwrap(), None).unwrap()
}

#[test]
fn built_in_components_match_python_rdkit_on_the_golden_molecules() {
    let Some(reference) = common::rdkit_reference() else {
        return;
    };
    let expected: Vec<Value> = std::fs::read_to_string(&reference)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(expected.len() >= 100, "{} molecules", expected.len());
    assert!(
        expected[0]["rdkit_version"]
            .as_str()
            .unwrap()
            .starts_with("2022.09"),
        "the reference must be RDKit 2022.09: {}",
        expected[0]["rdkit_version"]
    );
    let smiles: Vec<String> = expected
        .iter()
        .map(|e| e["smiles"].as_str().unwrap().to_owned())
        .collect();
    let objective = objective();
    let scored = score_smiles(&objective, &smiles, 64, &InputBounds::default()).unwrap();
    let mut worst = 0.0f64;
    let mut worst_drug_likeness = 0.0f64;
    for (e, s) in expected.iter().zip(scored) {
        let s = s.unwrap_or_else(|err| panic!("{}: {err}", e["smiles"]));
        let components = s
            .components
            .expect("a user's objective reports its components");
        let raw = |name: &str| {
            components
                .get(name)
                .unwrap_or_else(|| panic!("no component {name}"))
                .raw
        };
        for name in DESCRIPTORS
            .iter()
            .copied()
            .chain(["similarity_morgan", "similarity_rdkit"])
        {
            let want = e[name].as_f64().unwrap();
            let got = raw(name);
            let error = (got - want).abs() / want.abs().max(1.0);
            assert!(
                error <= 1e-6,
                "{}: {name} is {got}, Python RDKit says {want}",
                e["smiles"]
            );
            worst = worst.max(error);
        }
        for name in ["qed", "sa"] {
            let want = e[name].as_f64().unwrap();
            let got = raw(name);
            assert!(
                (got - want).abs() <= 1e-4,
                "{}: {name} is {got}, Python RDKit says {want}",
                e["smiles"]
            );
            worst_drug_likeness = worst_drug_likeness.max((got - want).abs());
        }
        for (k, matches) in e["matches"].as_array().unwrap().iter().enumerate() {
            let want = if matches.as_bool().unwrap() { 1.0 } else { 0.0 };
            assert_eq!(
                raw(&format!("match{k}")),
                want,
                "{}: {}",
                e["smiles"],
                SMARTS[k]
            );
        }
    }
    eprintln!(
        "{} molecules: the largest relative difference from Python RDKit is {worst:e} (descriptors, \
         similarity), the largest absolute one {worst_drug_likeness:e} (QED, SA)",
        expected.len()
    );
}
