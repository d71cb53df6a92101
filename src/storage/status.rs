//! A run's lifecycle, as stored in the `runs` table and in its `status` events.

use serde::{Deserialize, Serialize};

use super::{by_name, Result};

/// A run's lifecycle (the `status` events carry the same names). Stored as its name; a name not
/// listed here is a decoding error, never taken for another status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    Queued,
    Running,
    Finished,
    Failed,
    Stopped,
    Interrupted,
}

impl RunStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            RunStatus::Queued => "queued",
            RunStatus::Running => "running",
            RunStatus::Finished => "finished",
            RunStatus::Failed => "failed",
            RunStatus::Stopped => "stopped",
            RunStatus::Interrupted => "interrupted",
        }
    }

    const ALL: [RunStatus; 6] = [
        RunStatus::Queued,
        RunStatus::Running,
        RunStatus::Finished,
        RunStatus::Failed,
        RunStatus::Stopped,
        RunStatus::Interrupted,
    ];

    /// The status stored as `name`; an unknown name is an error.
    pub fn parse(name: &str) -> Result<Self> {
        by_name(&Self::ALL, Self::as_str, "run status", name)
    }

    /// No further events follow this status unless the run is resumed.
    pub fn is_final(self) -> bool {
        matches!(
            self,
            RunStatus::Finished | RunStatus::Failed | RunStatus::Stopped | RunStatus::Interrupted
        )
    }
}
