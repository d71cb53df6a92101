//! A graceful stop on SIGINT / SIGTERM: long commands finish the unit of work in progress, save
//! what they have and exit, so that re-running them continues instead of redoing work.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::Context;
use signal_hook::consts::{SIGINT, SIGTERM};

/// Set once SIGINT or SIGTERM arrives.
#[derive(Clone)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// Installs the handlers. The first signal only sets the flag; a second one (an impatient
    /// Ctrl-C) exits at once, as if there were no handler.
    pub fn install() -> anyhow::Result<Self> {
        let flag = Arc::new(AtomicBool::new(false));
        for signal in [SIGINT, SIGTERM] {
            signal_hook::flag::register_conditional_shutdown(signal, 130, Arc::clone(&flag))
                .context("installing the signal handlers")?;
            signal_hook::flag::register(signal, Arc::clone(&flag))
                .context("installing the signal handlers")?;
        }
        Ok(StopFlag(flag))
    }

    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// The flag itself, for library code that polls it.
    pub fn flag(&self) -> &AtomicBool {
        &self.0
    }
}
