//! In-process fuzzing of every entry point that reads input a user or a disk hands us: the grid
//! YAML, the command-line overrides, each dataset loader, and the files read back on resume and
//! report (checkpoints, the dataset cache, results, plans, histories, trajectories).
//!
//! Why not libFuzzer here: a coverage-guided build instruments every crate, burn and polars
//! included, on the nightly toolchain: a second 20-minute cold build that CI cannot afford. This
//! driver runs on the stable test binary instead. It mutates valid seed inputs the way libFuzzer's
//! default mutators do (bit flips, interesting bytes and numbers, format tokens, deletions,
//! duplications, splices, line swaps, truncation) and keeps, as cheap feedback, every input that
//! produced an outcome not seen before (an error class, or a successful load).
//!
//! Each input must end in `Ok` or in an error that names its file, within [`SLOW`]. A panic, a
//! violated invariant, or a slow input is a finding: it is written to
//! `target/fuzz-findings/<target>/` and the test fails. Fixed findings are committed under
//! `tests/fuzz/regressions/<target>/` and replayed first on every run.
//!
//! `CTIN_EXP_FUZZ_SECONDS` (default 1) is each target's budget; `CTIN_EXP_FUZZ_SEED` replays a
//! run (the seed is printed). Figures per target go to `target/fuzz-stats/<target>.json`;
//! `CTIN_EXP_FUZZ_CORPUS_OUT=DIR` writes the inputs kept to `DIR/<target>/` (the seed corpus of
//! the libFuzzer targets).

pub mod checks;
mod targets;

pub use checks::Verdict;

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::cell::{Cell, RefCell};
use std::collections::HashSet;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, Once};
use std::time::{Duration, Instant};

/// An input taking longer than this is a finding (a YAML bomb, a quadratic loop).
const SLOW: Duration = Duration::from_secs(2);
/// An input taking longer than this is a hang: the input is saved and the process aborted,
/// since a thread cannot be interrupted.
const HANG: Duration = Duration::from_secs(60);
/// Inputs kept for mutation (seeds and novel ones).
const POOL_LIMIT: usize = 400;

/// Feeds one input to an entry point and checks what came back.
pub type Feed = Box<dyn FnMut(&[u8]) -> Verdict>;

/// The input being fed and since when (for the watchdog).
type InFlight = Arc<Mutex<Option<(Instant, Vec<u8>)>>>;

/// One entry point under test.
pub struct Target {
    pub name: &'static str,
    /// Valid inputs the mutator starts from.
    pub seeds: Vec<Vec<u8>>,
    /// Tokens of the format, inserted whole by the mutator.
    pub dictionary: &'static [&'static str],
    /// Feeds one input to the entry point and checks what came back.
    pub run: Feed,
}

/// The figures of one fuzzing run.
#[derive(Debug, serde::Serialize)]
pub struct Stats {
    pub target: String,
    pub seed: u64,
    pub seconds: f64,
    pub executions: u64,
    pub distinct_outcomes: usize,
    pub regressions_replayed: usize,
    pub slowest_ms: f64,
    pub findings: Vec<String>,
}

thread_local! {
    /// Set while this thread feeds a fuzz input: its panics are findings, not test output.
    static FUZZING: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<String> = const { RefCell::new(String::new()) };
}

/// Panics on fuzzing threads are recorded quietly; other threads keep the default report.
fn install_panic_hook() {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if FUZZING.with(Cell::get) {
                let at = info
                    .location()
                    .map(|l| format!(" at {}:{}", l.file(), l.line()))
                    .unwrap_or_default();
                let message = info
                    .payload()
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| info.payload().downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "non-string panic".into());
                LAST_PANIC.with(|p| *p.borrow_mut() = format!("{message}{at}"));
            } else {
                default(info);
            }
        }));
    });
}

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn findings_dir(target: &str) -> PathBuf {
    repo().join("target/fuzz-findings").join(target)
}

/// An error class for novelty: digits and quoted text collapsed, so that "row 12" and "row 13"
/// are one outcome but "row N: decreasing timestamp" and "row N: not finite" are two.
pub fn outcome_class(message: &str) -> String {
    let mut class = String::new();
    let mut in_quote = false;
    for c in message.chars() {
        match c {
            '"' | '`' | '\'' => {
                in_quote = !in_quote;
                class.push('"');
            }
            _ if in_quote => {}
            '0'..='9' => {
                if !class.ends_with('#') {
                    class.push('#');
                }
            }
            _ => class.push(c),
        }
    }
    class.chars().take(160).collect()
}

/// Interesting numbers, as text: boundaries, non-finite values, overflow.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-320",
    "1e999",
    "18446744073709551616",
    "-9223372036854775809",
    "4294967296",
    "0.5",
    "99999999999",
    "0x10",
];
const BYTES: &[u8] = &[
    0, 0xff, 0x7f, 0x80, b'\n', b'\r', b'\t', b' ', b',', b'"', b'\\', b'#',
];
const WORDS: &[u64] = &[
    0,
    1,
    0x7f,
    0xff,
    0xffff,
    0x7fff_ffff,
    0xffff_ffff,
    1 << 32,
    u64::MAX,
];

struct Mutator<'a> {
    rng: StdRng,
    dictionary: &'a [&'a str],
    max_len: usize,
}

impl Mutator<'_> {
    fn mutate(&mut self, parent: &[u8], other: &[u8]) -> Vec<u8> {
        let mut input = parent.to_vec();
        for _ in 0..self.rng.random_range(1..=4) {
            self.mutate_once(&mut input, other);
        }
        input.truncate(self.max_len);
        input
    }

    fn position(&mut self, len: usize) -> usize {
        self.rng.random_range(0..=len)
    }

    fn mutate_once(&mut self, input: &mut Vec<u8>, other: &[u8]) {
        let len = input.len();
        match self.rng.random_range(0..12) {
            0 if len > 0 => {
                let i = self.rng.random_range(0..len);
                input[i] ^= 1 << self.rng.random_range(0..8);
            }
            1 if len > 0 => {
                let i = self.rng.random_range(0..len);
                input[i] = BYTES[self.rng.random_range(0..BYTES.len())];
            }
            2 if !self.dictionary.is_empty() => {
                let token = self.dictionary[self.rng.random_range(0..self.dictionary.len())];
                let at = self.position(len);
                input.splice(at..at, token.bytes());
            }
            3 if len > 0 => {
                let start = self.rng.random_range(0..len);
                let end = (start + self.rng.random_range(1..=64)).min(len);
                input.drain(start..end);
            }
            4 if len > 0 => {
                let start = self.rng.random_range(0..len);
                let end = (start + self.rng.random_range(1..=256)).min(len);
                let copy = input[start..end].to_vec();
                let at = self.position(len);
                input.splice(at..at, copy);
            }
            5 => {
                let at = self.position(len);
                input.truncate(at);
            }
            6 => {
                // Splice: this input's head, another's tail.
                let head = self.position(len);
                let tail = self.position(other.len());
                input.truncate(head);
                input.extend_from_slice(&other[tail..]);
            }
            7 => self.replace_number(input),
            8 => {
                let at = self.position(len);
                let random: Vec<u8> = (0..self.rng.random_range(1..=8))
                    .map(|_| self.rng.random())
                    .collect();
                input.splice(at..at, random);
            }
            9 => self.swap_lines(input),
            10 if len >= 8 => {
                // A length or offset field of a binary format.
                let at = self.rng.random_range(0..=len - 8);
                let word = WORDS[self.rng.random_range(0..WORDS.len())];
                let width = [1, 2, 4, 8][self.rng.random_range(0..4)];
                input[at..at + width].copy_from_slice(&word.to_le_bytes()[..width]);
            }
            11 if len > 0 => {
                // Repeat a short run many times (deep nesting, long lines).
                let start = self.rng.random_range(0..len);
                let end = (start + self.rng.random_range(1..=4)).min(len);
                let unit = input[start..end].to_vec();
                let times = self.rng.random_range(2..=512);
                let at = self.position(len);
                input.splice(at..at, unit.repeat(times));
            }
            _ => {
                let at = self.position(len);
                input.insert(at, self.rng.random());
            }
        }
    }

    /// Replaces the number around a random digit with an interesting one.
    fn replace_number(&mut self, input: &mut Vec<u8>) {
        let digits: Vec<usize> = (0..input.len())
            .filter(|&i| input[i].is_ascii_digit())
            .collect();
        if digits.is_empty() {
            return;
        }
        let i = digits[self.rng.random_range(0..digits.len())];
        let number_char = |b: u8| b.is_ascii_digit() || matches!(b, b'.' | b'-' | b'e' | b'+');
        let mut start = i;
        while start > 0 && number_char(input[start - 1]) {
            start -= 1;
        }
        let mut end = i;
        while end < input.len() && number_char(input[end]) {
            end += 1;
        }
        let number = NUMBERS[self.rng.random_range(0..NUMBERS.len())];
        input.splice(start..end, number.bytes());
    }

    /// Swaps two lines (rows out of order, a header moved into the data).
    fn swap_lines(&mut self, input: &mut Vec<u8>) {
        let text = input.clone();
        let mut lines: Vec<&[u8]> = text.split(|&b| b == b'\n').collect();
        if lines.len() < 2 {
            return;
        }
        let a = self.rng.random_range(0..lines.len());
        let b = self.rng.random_range(0..lines.len());
        lines.swap(a, b);
        *input = lines.join(&b'\n');
    }
}

/// What went wrong with one input, if anything.
enum Finding {
    Panic(String),
    Invariant(String),
    Slow(Duration),
}

/// Feeds one input, catching panics and timing it.
fn execute(target: &mut Target, input: &[u8], watched: &Watchdog) -> (Option<Finding>, String) {
    watched.start(input);
    FUZZING.with(|f| f.set(true));
    let started = Instant::now();
    let verdict = catch_unwind(AssertUnwindSafe(|| (target.run)(input)));
    let took = started.elapsed();
    FUZZING.with(|f| f.set(false));
    watched.stop();
    match verdict {
        Err(_) => {
            let message = LAST_PANIC.with(|p| p.borrow().clone());
            (
                Some(Finding::Panic(message.clone())),
                format!("panic {message}"),
            )
        }
        Ok(Err(why)) => (Some(Finding::Invariant(why.clone())), why),
        Ok(Ok(_)) if took > SLOW => (Some(Finding::Slow(took)), "slow".into()),
        Ok(Ok(outcome)) => (None, outcome),
    }
}

/// Aborts the process on a hung input, after saving it: the test would otherwise never end.
struct Watchdog {
    state: InFlight,
    /// The input being fed, on disk (`target/fuzz-findings/<target>/in-flight.in`).
    in_flight: PathBuf,
}

impl Watchdog {
    fn new(target: &'static str) -> Watchdog {
        let state: InFlight = Arc::new(Mutex::new(None));
        let watched = Arc::downgrade(&state);
        std::thread::spawn(move || {
            while let Some(state) = watched.upgrade() {
                if let Some((since, input)) = &*state.lock().unwrap()
                    && since.elapsed() > HANG
                {
                    let path = save_finding(target, input, "hang: no answer within 60 s");
                    eprintln!("fuzz {target}: hang on {}; aborting", path.display());
                    std::process::abort();
                }
                drop(state);
                std::thread::sleep(Duration::from_millis(500));
            }
        });
        let in_flight = findings_dir(target).join("in-flight.in");
        std::fs::create_dir_all(findings_dir(target)).expect("create the findings folder");
        Watchdog { state, in_flight }
    }

    fn start(&self, input: &[u8]) {
        // On disk too: an abort (stack overflow, failed allocation) ends the process with no
        // chance to save it; the next run finds it there.
        std::fs::write(&self.in_flight, input).expect("write the in-flight input");
        *self.state.lock().unwrap() = Some((Instant::now(), input.to_vec()));
    }

    fn stop(&self) {
        *self.state.lock().unwrap() = None;
    }
}

fn save_finding(target: &str, input: &[u8], why: &str) -> PathBuf {
    let dir = findings_dir(target);
    std::fs::create_dir_all(&dir).expect("create the findings folder");
    let name = blake3::hash(input).to_hex()[..16].to_string();
    let path = dir.join(format!("{name}.in"));
    std::fs::write(&path, input).expect("save the finding");
    std::fs::write(dir.join(format!("{name}.txt")), why).expect("save the finding's reason");
    path
}

fn describe(finding: &Finding) -> String {
    match finding {
        Finding::Panic(message) => format!("panicked: {message}"),
        Finding::Invariant(why) => format!("invariant violated: {why}"),
        Finding::Slow(took) => format!(
            "slow: {:.2} s (limit {} s)",
            took.as_secs_f64(),
            SLOW.as_secs()
        ),
    }
}

fn budget() -> Duration {
    let seconds = std::env::var("CTIN_EXP_FUZZ_SECONDS")
        .ok()
        .map(|s| {
            s.parse::<f64>()
                .expect("CTIN_EXP_FUZZ_SECONDS is a number of seconds")
        })
        .unwrap_or(1.0);
    Duration::from_secs_f64(seconds)
}

fn seed_for(target: &str) -> u64 {
    match std::env::var("CTIN_EXP_FUZZ_SEED") {
        Ok(seed) => seed.parse().expect("CTIN_EXP_FUZZ_SEED is an integer"),
        Err(_) => {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64;
            now ^ u64::from_le_bytes(
                blake3::hash(target.as_bytes()).as_bytes()[..8]
                    .try_into()
                    .unwrap(),
            )
        }
    }
}

/// The committed inputs of findings fixed earlier.
fn regressions(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = repo().join("tests/fuzz/regressions").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|entries| entries.map(|e| e.unwrap().path()).collect())
        .unwrap_or_default();
    files.sort();
    files
        .into_iter()
        .map(|path| {
            let bytes = std::fs::read(&path).unwrap();
            (path, bytes)
        })
        .collect()
}

/// Replays the regressions and seeds, then mutates for the budget; fails on any finding.
pub fn fuzz(mut target: Target) -> Stats {
    install_panic_hook();
    let name = target.name;
    let seed = seed_for(name);
    // An input left in flight by an earlier run that did not finish (it may have killed the
    // process: abort, stack overflow, out of memory; or the run was stopped): replayed first.
    let died_on = std::fs::read(findings_dir(name).join("in-flight.in")).ok();
    let watchdog = Watchdog::new(name);
    let started = Instant::now();
    let mut findings: Vec<String> = Vec::new();
    let report = |input: &[u8], finding: &Finding, findings: &mut Vec<String>| {
        let why = describe(finding);
        let path = save_finding(name, input, &why);
        findings.push(format!("{}: {why}", path.display()));
    };
    let mut slowest = Duration::ZERO;
    let mut executions = 0u64;

    if let Some(input) = died_on {
        // If it kills the process again, it is left in flight again: every run fails on it.
        let (finding, _) = execute(&mut target, &input, &watchdog);
        executions += 1;
        if let Some(finding) = finding {
            report(&input, &finding, &mut findings);
        }
    }
    let replayed = regressions(name);
    for (path, input) in &replayed {
        let (finding, _) = execute(&mut target, input, &watchdog);
        executions += 1;
        if let Some(finding) = finding {
            findings.push(format!(
                "regression {}: {}",
                path.display(),
                describe(&finding)
            ));
        }
    }
    let mut outcomes: HashSet<String> = HashSet::new();
    let mut pool: Vec<Vec<u8>> = Vec::new();
    for input in std::mem::take(&mut target.seeds) {
        let (finding, outcome) = execute(&mut target, &input, &watchdog);
        executions += 1;
        if let Some(finding) = &finding {
            report(&input, finding, &mut findings);
        }
        outcomes.insert(outcome_class(&outcome));
        pool.push(input);
    }
    assert!(!pool.is_empty(), "fuzz target {name} has no seeds");
    let max_len = pool.iter().map(Vec::len).max().unwrap_or(0) * 2 + 4096;
    let mut mutator = Mutator {
        rng: StdRng::seed_from_u64(seed),
        dictionary: target.dictionary,
        max_len,
    };
    // The budget is for mutations: replaying seeds on a loaded machine must not use it up.
    let replays = executions;
    let deadline = Instant::now() + budget();
    while (Instant::now() < deadline || executions == replays) && findings.len() < 10 {
        let parent = &pool[mutator.rng.random_range(0..pool.len())];
        let other = &pool[mutator.rng.random_range(0..pool.len())];
        let input = mutator.mutate(parent, other);
        let began = Instant::now();
        let (finding, outcome) = execute(&mut target, &input, &watchdog);
        slowest = slowest.max(began.elapsed());
        executions += 1;
        match finding {
            Some(finding) => report(&input, &finding, &mut findings),
            None => {
                if outcomes.insert(outcome_class(&outcome)) && pool.len() < POOL_LIMIT {
                    pool.push(input);
                }
            }
        }
    }
    let _ = std::fs::remove_file(&watchdog.in_flight);
    let stats = Stats {
        target: name.to_string(),
        seed,
        seconds: started.elapsed().as_secs_f64(),
        executions,
        distinct_outcomes: outcomes.len(),
        regressions_replayed: replayed.len(),
        slowest_ms: slowest.as_secs_f64() * 1e3,
        findings,
    };
    // The inputs kept, as a seed corpus for the coverage-guided targets (tests/fuzz/libfuzzer).
    if let Ok(out) = std::env::var("CTIN_EXP_FUZZ_CORPUS_OUT") {
        let dir = PathBuf::from(out).join(name);
        std::fs::create_dir_all(&dir).unwrap();
        for input in &pool {
            let file = blake3::hash(input).to_hex()[..16].to_string();
            std::fs::write(dir.join(file), input).unwrap();
        }
    }
    let stats_dir = repo().join("target/fuzz-stats");
    std::fs::create_dir_all(&stats_dir).unwrap();
    std::fs::write(
        stats_dir.join(format!("{name}.json")),
        serde_json::to_vec_pretty(&stats).unwrap(),
    )
    .unwrap();
    eprintln!(
        "fuzz {name}: {} executions in {:.1} s, {} distinct outcomes, slowest {:.0} ms, seed {seed}",
        stats.executions, stats.seconds, stats.distinct_outcomes, stats.slowest_ms
    );
    stats
}

/// Fuzzes one target and fails the test on any finding.
pub fn check(target: Target) {
    let stats = fuzz(target);
    assert!(
        stats.findings.is_empty(),
        "fuzz {}: {} finding(s) (replay with CTIN_EXP_FUZZ_SEED={}):\n{}",
        stats.target,
        stats.findings.len(),
        stats.seed,
        stats.findings.join("\n")
    );
}

#[test]
fn the_outcome_class_ignores_numbers_and_quoted_text() {
    assert_eq!(
        outcome_class("f.csv: t: row 12: decreasing timestamp (3 after \"4\")"),
        outcome_class("f.csv: t: row 9: decreasing timestamp (1 after \"x\")")
    );
    assert_ne!(
        outcome_class("row 1: NaN"),
        outcome_class("row 1: duplicate")
    );
}

#[test]
fn a_panicking_target_is_a_finding_saved_with_its_input() {
    let target = Target {
        name: "self-test",
        seeds: vec![b"ok".to_vec()],
        dictionary: &["boom"],
        run: Box::new(|input| {
            if input.windows(4).any(|w| w == b"boom") {
                panic!("found the bomb");
            }
            Ok("ok".into())
        }),
    };
    let _ = std::fs::remove_dir_all(findings_dir("self-test"));
    let stats = fuzz(target);
    assert!(
        stats
            .findings
            .iter()
            .any(|f| f.contains("panicked: found the bomb")),
        "{:?}",
        stats.findings
    );
    let saved = std::fs::read_dir(findings_dir("self-test"))
        .unwrap()
        .count();
    assert!(saved >= 2, "the input and its reason are saved");
    let _ = std::fs::remove_dir_all(findings_dir("self-test"));
}
