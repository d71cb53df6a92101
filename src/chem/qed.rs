//! QED, the quantitative estimate of drug-likeness (Bickerton et al. 2012), as RDKit 2022.09's
//! `rdkit.Chem.QED.qed` computes it with its default (mean) weights: eight properties of the molecule
//! without explicit hydrogens, each mapped to a desirability by an asymmetric double sigmoid
//!
//!   d(x) = [a + b / (1 + e^(−(x − c + d/2) / e)) · (1 − 1 / (1 + e^(−(x − c − d/2) / f)))] / d_max,
//!
//! combined by the weighted geometric mean QED = exp(Σ_i w_i ln d_i / Σ_i w_i). The patterns
//! (hydrogen-bond acceptors, structural alerts) are the paper's, as RDKit lists them
//! (data/qed/).

use std::cell::OnceCell;

use super::ffi::bridge;
use super::{Descriptor, Molecule, SmartsPattern};

/// One property's desirability function: (a, b, c, d, e, f, d_max).
type Ads = [f64; 7];

/// The eight properties, in QED's order, with their ADS parameters and mean weights (RDKit's
/// `adsParameters` and `WEIGHT_MEAN`).
const PROPERTIES: [(&str, Ads, f64); 8] = [
    (
        "MW",
        [
            2.817065973,
            392.5754953,
            290.7489764,
            2.419764353,
            49.22325677,
            65.37051707,
            104.9805561,
        ],
        0.66,
    ),
    (
        "ALOGP",
        [
            3.172690585,
            137.8624751,
            2.534937431,
            4.581497897,
            0.822739154,
            0.576295591,
            131.3186604,
        ],
        0.46,
    ),
    (
        "HBA",
        [
            2.948620388,
            160.4605972,
            3.615294657,
            4.435986202,
            0.290141953,
            1.300669958,
            148.7763046,
        ],
        0.05,
    ),
    (
        "HBD",
        [
            1.618662227,
            1010.051101,
            0.985094388,
            1e-9,
            0.713820843,
            0.920922555,
            258.1632616,
        ],
        0.61,
    ),
    (
        "PSA",
        [
            1.876861559,
            125.2232657,
            62.90773554,
            87.83366614,
            12.01999824,
            28.51324732,
            104.5686167,
        ],
        0.06,
    ),
    (
        "ROTB",
        [
            0.01,
            272.4121427,
            2.558379970,
            1.565547684,
            1.271567166,
            2.758063707,
            105.4420403,
        ],
        0.65,
    ),
    (
        "AROM",
        [
            3.217788970,
            957.7374108,
            2.274627939,
            1e-9,
            1.317690384,
            0.375760881,
            312.3372610,
        ],
        0.48,
    ),
    (
        "ALERTS",
        [
            0.01,
            1199.094025,
            -0.09002883,
            1e-9,
            0.185904477,
            0.875193782,
            417.7253140,
        ],
        0.95,
    ),
];

/// Atoms of aliphatic rings, deleted before counting aromatic rings.
const ALIPHATIC_RINGS: &str = "[$([A;R][!a])]";

/// QED's patterns, parsed once per thread (an RDKit query cannot cross threads).
struct Patterns {
    acceptors: Vec<SmartsPattern>,
    alerts: Vec<SmartsPattern>,
    aliphatic_rings: SmartsPattern,
}

thread_local! {
    static PATTERNS: OnceCell<Patterns> = const { OnceCell::new() };
}

/// The SMARTS of a data/qed/ file: its lines but comments.
fn smarts_lines(text: &'static str) -> impl Iterator<Item = &'static str> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
}

fn parse_all(text: &'static str) -> Vec<SmartsPattern> {
    smarts_lines(text)
        .map(|s| SmartsPattern::parse(s).expect("QED's patterns are valid SMARTS"))
        .collect()
}

fn patterns() -> Patterns {
    Patterns {
        acceptors: parse_all(include_str!("../../data/qed/acceptors.smarts")),
        alerts: parse_all(include_str!("../../data/qed/alerts.smarts")),
        aliphatic_rings: SmartsPattern::parse(ALIPHATIC_RINGS)
            .expect("the aliphatic-ring pattern is valid SMARTS"),
    }
}

/// QED's eight properties of a molecule, in [`PROPERTIES`]' order (`QED.properties`).
pub fn qed_properties(mol: &Molecule) -> [f64; 8] {
    let mol = Molecule::from_ptr(bridge::without_hs(mol.rd()))
        .expect("removing hydrogens keeps a molecule");
    let d = |which| mol.descriptor(which);
    PATTERNS.with(|cell| {
        let p = cell.get_or_init(patterns);
        let acceptors: u32 = p
            .acceptors
            .iter()
            .map(|a| bridge::count_matches(mol.rd(), a.query()))
            .sum();
        let alerts = p.alerts.iter().filter(|a| a.matches(&mol)).count();
        [
            d(Descriptor::MolWt),
            d(Descriptor::LogP),
            f64::from(acceptors),
            d(Descriptor::Hbd),
            d(Descriptor::Tpsa),
            f64::from(bridge::rotatable_bonds_strict(mol.rd())),
            f64::from(bridge::rings_without(mol.rd(), p.aliphatic_rings.query())),
            alerts as f64,
        ]
    })
}

/// The desirability of property value `x`.
fn ads(x: f64, [a, b, c, d, e, f, d_max]: Ads) -> f64 {
    let exp1 = 1.0 + (-(x - c + d / 2.0) / e).exp();
    let exp2 = 1.0 + (-(x - c - d / 2.0) / f).exp();
    (a + b / exp1 * (1.0 - 1.0 / exp2)) / d_max
}

impl Molecule {
    /// QED with the mean weights (`rdkit.Chem.QED.qed(mol)`), in (0, 1].
    pub fn qed(&self) -> f64 {
        let properties = qed_properties(self);
        let (sum, weights) = PROPERTIES.iter().zip(properties).fold(
            (0.0, 0.0),
            |(sum, weights), ((_, ads_parameters, w), x)| {
                (sum + w * ads(x, *ads_parameters).ln(), weights + w)
            },
        );
        (sum / weights).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_patterns_are_rdkits_lists() {
        let acceptors = smarts_lines(include_str!("../../data/qed/acceptors.smarts")).count();
        let alerts = smarts_lines(include_str!("../../data/qed/alerts.smarts")).count();
        assert_eq!((acceptors, alerts), (11, 116));
    }

    /// The examples of RDKit's own docstring (values from the original implementation).
    #[test]
    fn qed_of_the_papers_examples() {
        for (smiles, expected) in [
            ("N=C(CCSCc1csc(N=C(N)N)n1)NS(N)(=O)=O", 0.253),
            ("CNC(=NCCSCc1nc[nH]c1C)NC#N", 0.234),
            ("CCCCCNC(=N)NN=Cc1c[nH]c2ccc(CO)cc12", 0.234),
        ] {
            let qed = Molecule::from_smiles(smiles).unwrap().qed();
            assert!((qed - expected).abs() < 1e-3, "{smiles}: {qed}");
        }
    }
}
