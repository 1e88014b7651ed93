//! Running a plan: executors behind one trait, and the local scheduler that keeps a core budget
//! busy, commits each result as soon as its run ends, and skips runs that are already committed.

pub mod events;
pub mod executor;
pub mod local;
pub mod mock;
pub mod process;
pub mod slurm;
pub mod stop;

pub use events::{ConsoleReporter, EventLog, Reporter, RunEvent, Tee};
pub use executor::{Executor, Outcome, RunContext};
pub use local::{AttemptEnd, SweepOptions, SweepSummary, attempt, machine_cores, run_sweep};
pub use mock::MockExecutor;
pub use process::ProcessExecutor;
pub use stop::StopFlag;
