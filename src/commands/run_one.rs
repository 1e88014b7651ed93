//! `ctin-exp run-one`: one planned run trained in this process (what the process executor and
//! Slurm tasks start).

use super::{AppError, results_dir};
use crate::cli::CacheOptions;
use crate::data::cache::DatasetCache;
use crate::plan::RunId;
use crate::sched::{AttemptEnd, ConsoleReporter, Reporter, StopFlag};
use crate::train::TrainExecutor;
use std::io::{Read, Write};
use std::path::Path;

/// `run-one RUN_DIR`: one attempt at one run, its events as JSON lines on stdout.
pub(super) fn run_one(
    run_dir: &Path,
    watch_stdin: bool,
    cache: &CacheOptions,
) -> Result<(), AppError> {
    let not_a_run = |why: &str| AppError::NotResults {
        path: run_dir.to_path_buf(),
        why: why.to_string(),
    };
    let id = run_dir
        .file_name()
        .and_then(|n| n.to_str())
        .filter(|n| RunId::is_valid(n))
        .ok_or_else(|| not_a_run("expected RESULTS/runs/<16-hex-digit run id>"))?;
    let results = run_dir
        .parent()
        .filter(|p| p.file_name().is_some_and(|n| n == "runs"))
        .and_then(Path::parent)
        .ok_or_else(|| not_a_run("expected RESULTS/runs/<run id>"))?;
    let store = results_dir(results)?;
    let plan = store.read_plan()?;
    let run = plan
        .runs
        .iter()
        .find(|r| r.id.0 == id)
        .ok_or_else(|| not_a_run("its plan.json has no run with this id"))?;
    let stop = StopFlag::on_signals().map_err(|source| AppError::System {
        what: "failed to install signal handlers".into(),
        source,
    })?;
    if watch_stdin {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut sink = [0u8; 256];
            // Until the other end closes (or breaks): then stop as if sent SIGHUP.
            while matches!(std::io::stdin().read(&mut sink), Ok(n) if n > 0) {}
            stop.request(signal_hook::consts::SIGHUP);
        });
    }
    let executor = TrainExecutor::new(DatasetCache::new(cache.folder()));
    let (sender, receiver) = std::sync::mpsc::channel();
    let printer = std::thread::spawn(move || {
        let mut console = ConsoleReporter::new(true);
        for event in receiver {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(
                out,
                "{}",
                serde_json::to_string(&event).expect("events always serialise")
            );
            let _ = out.flush();
            console.report(&event);
        }
    });
    let end = crate::sched::attempt(run, &store, &executor, &sender, &stop);
    drop(sender);
    let _ = printer.join();
    match end {
        AttemptEnd::Committed(_) | AttemptEnd::AlreadyDone => Ok(()),
        AttemptEnd::Interrupted => Err(AppError::Interrupted {
            signal: stop.requested().unwrap_or(0),
            interrupted: 1,
        }),
        AttemptEnd::CommitFailed => Err(AppError::CommitFailed { id: id.to_string() }),
    }
}
