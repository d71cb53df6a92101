//! The flags that bound what one input molecule may cost (`score`, `serve`, `worker`).

use fragflow::chem::SmilesLimits;
use fragflow::reward::InputBounds;

/// How large an input SMILES may be.
#[derive(Debug, Clone, clap::Args)]
pub struct SmilesLimitArgs {
    /// Longest input SMILES, in characters; a longer one is an error in its place, before RDKit
    /// reads it.
    #[arg(long, default_value_t = SmilesLimits::DEFAULT.max_chars)]
    pub max_smiles_chars: usize,
    /// Most heavy atoms of an input molecule; a larger one is an error in its place, before it is
    /// canonicalised, featurised or drawn.
    #[arg(long, default_value_t = SmilesLimits::DEFAULT.max_heavy_atoms)]
    pub max_heavy_atoms: usize,
}

impl SmilesLimitArgs {
    pub fn limits(&self) -> anyhow::Result<SmilesLimits> {
        anyhow::ensure!(
            self.max_smiles_chars >= 1 && self.max_heavy_atoms >= 1,
            "--max-smiles-chars and --max-heavy-atoms must be at least 1"
        );
        Ok(SmilesLimits {
            max_chars: self.max_smiles_chars,
            max_heavy_atoms: self.max_heavy_atoms,
        })
    }
}

/// The service's bounds on one input molecule: its size, and the time preparing it may take.
#[derive(Debug, Clone, clap::Args)]
pub struct InputBoundArgs {
    #[command(flatten)]
    pub limits: SmilesLimitArgs,
    /// Seconds that reading, canonicalising and featurising one input molecule may take in a score
    /// job; one that takes longer is an error in its place and the job moves on.
    #[arg(long, default_value_t = InputBounds::SERVICE.budget.map_or(10.0, |b| b.as_secs_f64()))]
    pub item_seconds: f64,
}

impl InputBoundArgs {
    pub fn bounds(&self) -> anyhow::Result<InputBounds> {
        let seconds = self.item_seconds;
        anyhow::ensure!(
            seconds.is_finite() && (0.01..=3600.0).contains(&seconds),
            "--item-seconds must be between 0.01 and 3600, got {seconds}"
        );
        Ok(InputBounds {
            limits: self.limits.limits()?,
            budget: Some(std::time::Duration::from_secs_f64(seconds)),
        })
    }
}
