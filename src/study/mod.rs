//! Studies: grids of training runs (methods × hyperparameters × seeds) and their report.
//!
//! `plan` expands a study file into runs; `record` is the study directory's own file (which runs,
//! from which commit, on which machine, for how long); `summary` condenses a run's samples into
//! the few numbers the report needs, so that the committed results stay small; `report`
//! aggregates runs across seeds (interquartile mean and range) into tables; `mechanism` adds the
//! mechanism metrics' table and late profiles; `plots` draws them.

pub mod batch_metrics;
pub mod control_report;
pub mod figures;
pub mod fronts;
pub mod grouping;
pub mod import;
pub mod mann_whitney;
pub mod mechanism;
pub mod plan;
pub mod plots;
pub mod record;
pub mod report;
pub mod two_sample;

pub use plan::{kind_of, ControlStudy, MoleculeStudy, PlanError, PlannedRun, Study};
pub use record::{Invocation, RunStatus, StudyRecord, StudyRun};
pub use report::{Report, StudyError};
