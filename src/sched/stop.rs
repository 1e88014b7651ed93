//! A request to stop a sweep early (SIGINT / SIGTERM), shared by the driver and every run.
//!
//! The handler only stores the signal number in an atomic (all a signal handler may safely do).
//! Runs poll the flag between batches: a run that sees it writes a checkpoint and returns as
//! interrupted, and the driver starts no new run. A second SIGINT kills at once, as users
//! expect of Ctrl-C twice.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Cheap to clone; every clone sees the same request.
#[derive(Debug, Clone, Default)]
pub struct StopFlag(Arc<AtomicUsize>, SignalledToStop);

/// Set by SIGINT, SIGTERM or SIGHUP whenever one came, whatever came after it (the time
/// warning overwrites the signal number).
type SignalledToStop = Arc<AtomicBool>;

impl StopFlag {
    pub fn new() -> Self {
        StopFlag::default()
    }

    /// A flag raised by SIGINT and SIGTERM (and SIGHUP, which Slurm and closed terminals send).
    pub fn on_signals() -> std::io::Result<Self> {
        use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
        let flag = StopFlag::new();
        let raised = flag.1.clone();
        for signal in [SIGINT, SIGTERM, SIGHUP] {
            // Order matters: the conditional exit is checked before the flag is raised, so the
            // first signal stops gracefully and only a second one exits at once.
            signal_hook::flag::register_conditional_shutdown(signal, 130, raised.clone())?;
            signal_hook::flag::register(signal, raised.clone())?;
            signal_hook::flag::register_usize(signal, flag.0.clone(), signal as usize)?;
        }
        Ok(flag)
    }

    /// Also raised by SIGUSR1, the warning Slurm sends a task before its time limit
    /// (`--signal=B:USR1@N`): the run stops as for SIGTERM, and [`time_is_up`](Self::time_is_up)
    /// tells its task to requeue itself. A SIGTERM after it still stops gracefully (it does not
    /// set the conditional exit's flag).
    pub fn also_on_time_warning(&self) -> std::io::Result<()> {
        use signal_hook::consts::SIGUSR1;
        signal_hook::flag::register_usize(SIGUSR1, self.0.clone(), SIGUSR1 as usize)?;
        Ok(())
    }

    /// True if the stop was asked for by a time limit's warning (SIGUSR1) alone. With a
    /// SIGINT/SIGTERM/SIGHUP before or after it (a cancel, or the limit's kill itself), false:
    /// a cancelled task must not come back, and a task the limit killed is the driver's to
    /// resubmit.
    pub fn time_is_up(&self) -> bool {
        self.requested() == Some(signal_hook::consts::SIGUSR1) && !self.1.load(Ordering::SeqCst)
    }

    /// Asks every run to stop (tests, and callers that stop a sweep for their own reasons).
    pub fn request(&self, signal: i32) {
        self.0.store(signal.max(1) as usize, Ordering::SeqCst);
    }

    /// The signal that asked to stop, if one did.
    pub fn requested(&self) -> Option<i32> {
        match self.0.load(Ordering::SeqCst) {
            0 => None,
            signal => Some(signal as i32),
        }
    }
}
