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
///
/// (Long: the attempt's steps in order (find the run, install the stops, note where its
/// training stood, attempt, requeue or report), each needing the ones before it.)
pub(super) fn run_one(
    run_dir: &Path,
    watch_stdin: bool,
    slurm_requeue: bool,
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
    let signals = |source| AppError::System {
        what: "failed to install signal handlers".into(),
        source,
    };
    let stop = StopFlag::on_signals().map_err(signals)?;
    if slurm_requeue {
        stop.also_on_time_warning().map_err(signals)?;
    }
    // Where this start found the run, to tell whether it got anywhere before its time was up
    // (a shared training's checkpoints are in its home run's folder).
    let trained_in = |store: &crate::store::ResultsDir| {
        run.training
            .as_ref()
            .and_then(|training| store.training_home(training))
            .unwrap_or_else(|| run.id.clone())
    };
    let found_at = slurm_requeue
        .then(|| crate::train::checkpoint::position(&store, &trained_in(&store)))
        .flatten();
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
    if matches!(end, AttemptEnd::Interrupted)
        && slurm_requeue
        && stop.time_is_up()
        && requeue_after_time_warning(&store, &run.id, &trained_in(&store), found_at)
    {
        // Back in the queue: this start did its part (Slurm ends it as requeued).
        return Ok(());
    }
    match end {
        AttemptEnd::Committed(_) | AttemptEnd::AlreadyDone => Ok(()),
        AttemptEnd::Interrupted => Err(AppError::Interrupted {
            signal: stop.requested().unwrap_or(0),
            interrupted: 1,
        }),
        AttemptEnd::CommitFailed => Err(AppError::CommitFailed { id: id.to_string() }),
    }
}

/// Slurm warned that this task's time limit is near, and the run has stopped at a checkpoint
/// (in `trained_in`'s folder: its own, or its shared training's home):
/// the task goes back in the queue if this start trained anything, so the next start resumes
/// there. A start that got nowhere is not requeued (it would be again and again); the run stays
/// pending, for the driver to resubmit (`policy.retries`) or report. True if requeued.
fn requeue_after_time_warning(
    store: &crate::store::ResultsDir,
    id: &RunId,
    trained_in: &RunId,
    found_at: Option<(usize, usize)>,
) -> bool {
    let now_at = crate::train::checkpoint::position(store, trained_in);
    let note = |message: String| {
        ConsoleReporter::new(true).report(&crate::sched::RunEvent::Note {
            id: id.clone(),
            message,
        })
    };
    let Some((epochs, batches)) = now_at.filter(|_| now_at > found_at) else {
        note(
            "Slurm's time limit is near and this start trained nothing since its checkpoint: \
             not requeued (raise the time limit, --time, or lower policy.slurm_warning_s)"
                .into(),
        );
        return false;
    };
    let at = format!("checkpointed after epoch {epochs}, batch {batches}");
    // Said before the requeue: Slurm ends this start once it is back in the queue.
    let requeued = crate::sched::slurm::this_array_task().and_then(|task| {
        note(format!(
            "Slurm's time limit is near: {at}; requeueing task {task}, its next start resumes \
             there"
        ));
        crate::sched::slurm::requeue(&task)
    });
    if let Err(e) = &requeued {
        note(format!(
            "Slurm's time limit is near: {at}, but the task could not be requeued ({e}); run \
             again to resume"
        ));
    }
    requeued.is_ok()
}
