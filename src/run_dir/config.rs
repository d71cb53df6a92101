//! What a run directory's config.toml holds, for either kind of run: the [`RunConfig`] contract
//! that molecule runs (`train::TrainConfig`) and control runs (`control::ControlConfig`) keep.

use serde::{Deserialize, Serialize};

/// What a run trains: a study's runs are all of one kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunKind {
    /// Molecules: `fragflow train` runs (TrainConfig).
    #[default]
    Molecule,
    /// Continuous control: `fragflow control train` runs (ControlConfig).
    Control,
}

impl std::fmt::Display for RunKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RunKind::Molecule => "molecule",
            RunKind::Control => "control",
        })
    }
}

/// The settings of one run, as its kind defines them: the one way a run's config.toml is read and
/// written, a run's settings are built from a table of keys (a study's grid), and a run directory
/// is checked before it continues.
pub trait RunConfig: Clone + PartialEq + Sized {
    const KIND: RunKind;

    /// The run's settings from its keys (the seed included), validated.
    fn from_table(table: toml::Table) -> Result<Self, String>;

    fn steps(&self) -> usize;

    /// Whether a run directory made with `self` may continue as `planned`: only the number of
    /// steps (and for molecules the thread count, which changes nothing but speed) may differ.
    fn continues_as(&self, planned: &Self) -> bool;

    /// The run's config.toml.
    fn to_toml(&self) -> String;

    /// A config.toml read back.
    fn from_toml(text: &str) -> Result<Self, String>;
}
