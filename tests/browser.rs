//! The report in a real browser: headless Chromium (Debian's `chromium`, installed by
//! `.ci/run`) driven over the DevTools protocol. The page must load without a console error,
//! an uncaught exception or a failed resource, and every figure must render with a size.
//!
//! With `CTIN_EXP_BROWSER_TESTS=1` (set by CI) a missing Chromium fails the test; without it the
//! test says it is skipped.

use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tungstenite::{Message, WebSocket};

/// How long the browser may take to start, load a page or answer.
const TIMEOUT: Duration = Duration::from_secs(60);

fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|name| {
            Command::new(name)
                .arg("--version")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success())
        })
}

/// A headless browser and one DevTools session with a page.
struct Browser {
    child: Child,
    socket: WebSocket<TcpStream>,
    session: String,
    next_id: u64,
    /// Events received while waiting for answers.
    events: Vec<Value>,
    _profile: tempfile::TempDir,
}

impl Browser {
    fn start(program: &str) -> Browser {
        let profile = tempfile::tempdir().unwrap();
        let mut child = Command::new(program)
            .args([
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                "--no-default-browser-check",
                "--allow-file-access-from-files",
                "--remote-debugging-port=0",
                "--window-size=1400,1000",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg("about:blank")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start chromium");
        // Chromium announces its DevTools endpoint on stderr.
        let stderr = child.stderr.take().unwrap();
        let (sender, receiver) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(url) = line.split("DevTools listening on ").nth(1) {
                    let _ = sender.send(url.trim().to_string());
                }
            }
        });
        let url = receiver
            .recv_timeout(TIMEOUT)
            .expect("chromium announces its DevTools endpoint");
        let address = url
            .trim_start_matches("ws://")
            .split('/')
            .next()
            .unwrap()
            .to_string();
        let stream = TcpStream::connect(&address).unwrap();
        stream.set_read_timeout(Some(TIMEOUT)).unwrap();
        let (socket, _) = tungstenite::client(url.as_str(), stream).expect("DevTools handshake");
        let mut browser = Browser {
            child,
            socket,
            session: String::new(),
            next_id: 0,
            events: Vec::new(),
            _profile: profile,
        };
        let target = browser.call("Target.createTarget", json!({ "url": "about:blank" }));
        let attached = browser.call(
            "Target.attachToTarget",
            json!({ "targetId": target["targetId"], "flatten": true }),
        );
        browser.session = attached["sessionId"].as_str().unwrap().to_string();
        for domain in ["Runtime.enable", "Log.enable", "Page.enable"] {
            browser.call(domain, json!({}));
        }
        browser
    }

    fn receive(&mut self) -> Value {
        loop {
            match self.socket.read().expect("a DevTools message") {
                Message::Text(text) => return serde_json::from_str(text.as_str()).unwrap(),
                Message::Close(_) => panic!("DevTools closed the connection"),
                _ => continue,
            }
        }
    }

    /// Sends a command (to the page's session once there is one) and returns its result.
    fn call(&mut self, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let mut message = json!({ "id": self.next_id, "method": method, "params": params });
        if !self.session.is_empty() {
            message["sessionId"] = json!(self.session);
        }
        self.socket
            .send(Message::Text(message.to_string().into()))
            .unwrap();
        loop {
            let reply = self.receive();
            if reply["id"] == json!(self.next_id) {
                assert!(reply.get("error").is_none(), "{method}: {reply}");
                return reply["result"].clone();
            }
            self.events.push(reply);
        }
    }

    /// Loads `page` and waits for its load event.
    fn open(&mut self, page: &Path) {
        self.events.clear();
        let url = format!("file://{}", page.canonicalize().unwrap().display());
        self.call("Page.navigate", json!({ "url": url }));
        let started = Instant::now();
        while !self
            .events
            .iter()
            .any(|e| e["method"] == "Page.loadEventFired")
        {
            assert!(started.elapsed() < TIMEOUT, "{url} did not load");
            let event = self.receive();
            self.events.push(event);
        }
    }

    /// Console errors, uncaught exceptions and failed loads seen since the page was opened.
    fn errors(&self) -> Vec<String> {
        self.events
            .iter()
            .filter_map(|e| match e["method"].as_str()? {
                "Runtime.exceptionThrown" => Some(e["params"]["exceptionDetails"].to_string()),
                "Runtime.consoleAPICalled"
                    if matches!(e["params"]["type"].as_str(), Some("error" | "assert")) =>
                {
                    Some(e["params"]["args"].to_string())
                }
                "Log.entryAdded" if e["params"]["entry"]["level"] == "error" => {
                    Some(e["params"]["entry"]["text"].to_string())
                }
                _ => None,
            })
            .collect()
    }

    /// Evaluates `expression` in the page; it must return a JSON string.
    fn evaluate(&mut self, expression: &str) -> Value {
        let result = self.call(
            "Runtime.evaluate",
            json!({ "expression": expression, "returnByValue": true, "awaitPromise": true }),
        );
        serde_json::from_str(result["result"]["value"].as_str().expect("a string")).unwrap()
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Every image of the page once decoded: its source, natural and laid-out size.
const IMAGES: &str = "Promise.all(Array.from(document.images).map(i => i.decode().then(() => true, () => false).then(ok => ({ src: i.getAttribute('src'), ok, natural: [i.naturalWidth, i.naturalHeight], shown: [i.getBoundingClientRect().width, i.getBoundingClientRect().height] })))).then(JSON.stringify)";

#[test]
fn the_report_loads_in_headless_chromium_without_errors_and_its_figures_render() {
    let required = std::env::var("CTIN_EXP_BROWSER_TESTS").is_ok_and(|v| v == "1");
    let Some(program) = chromium() else {
        assert!(
            !required,
            "CTIN_EXP_BROWSER_TESTS=1 but no chromium on PATH"
        );
        eprintln!(
            "skipped: no chromium on PATH (CI installs it and sets CTIN_EXP_BROWSER_TESTS=1)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let report = crate::report::paper_like_report(dir.path());
    let compare = crate::common::ctin_exp(
        dir.path(),
        &[
            "compare",
            "results/paperlike",
            "results/paperlike",
            "--out",
            "cmp",
        ],
    );
    assert!(
        compare.status.success(),
        "{}",
        crate::common::stderr(&compare)
    );

    let mut browser = Browser::start(program);
    browser.open(&report.join("index.html"));
    let images = browser.evaluate(IMAGES);
    assert_eq!(
        browser.errors(),
        Vec::<String>::new(),
        "the report logs errors"
    );
    let context: Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("context.json")).unwrap())
            .unwrap();
    let figures: Vec<&str> = context["figure_sections"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|s| s["figures"].as_array().unwrap())
        .map(|f| f["file"].as_str().unwrap())
        .collect();
    let images = images.as_array().unwrap();
    assert_eq!(images.len(), figures.len(), "{images:?}");
    assert!(figures.len() >= 10, "{figures:?}");
    for image in images {
        assert_eq!(image["ok"], true, "{image} did not decode");
        for size in ["natural", "shown"] {
            let (w, h) = (
                image[size][0].as_f64().unwrap(),
                image[size][1].as_f64().unwrap(),
            );
            assert!(w > 100.0 && h > 100.0, "{image}: {size} size {w} × {h}");
        }
    }
    let title = browser.evaluate("JSON.stringify(document.title)");
    assert_eq!(title, "ctin-exp report: paperlike");
    // The Claims table is there, and every run it links to is a row of the Runs table.
    let claims = browser.evaluate(
        "JSON.stringify([document.querySelectorAll('#claims-table tbody tr').length, \
         [...document.querySelectorAll('#claims-table a')].filter(a => \
         !document.getElementById(a.getAttribute('href').slice(1))).length])",
    );
    assert!(claims[0].as_u64().unwrap() > 0, "{claims}");
    assert_eq!(claims[1], 0, "claim links without a run row: {claims}");

    browser.open(&dir.path().join("cmp/index.html"));
    assert_eq!(
        browser.errors(),
        Vec::<String>::new(),
        "the comparison logs errors"
    );
    let verdict =
        browser.evaluate("JSON.stringify(document.querySelector('.verdict').textContent)");
    assert!(
        verdict.as_str().unwrap().contains("No regression"),
        "{verdict}"
    );
}

/// Script in a sequence name (a dataset folder) and in a run label (an axis value), shown by
/// the report as text: the page runs none of it, and no file of the report holds it unescaped.
#[test]
fn script_in_sequence_names_and_run_labels_is_shown_as_text_never_run() {
    let required = std::env::var("CTIN_EXP_BROWSER_TESTS").is_ok_and(|v| v == "1");
    let Some(program) = chromium() else {
        assert!(
            !required,
            "CTIN_EXP_BROWSER_TESTS=1 but no chromium on PATH"
        );
        eprintln!("skipped: no chromium on PATH");
        return;
    };
    use crate::common::{ctin_exp, stderr, write};
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "small.yaml",
        "name: small\nbase:\n  dataset: { subjects: 3, seen_subjects: 2, sequences_per_subject: 2, duration_s: 20.0 }\n",
    );
    let synth = ctin_exp(
        dir.path(),
        &["data", "synth", "data", "--grid", "small.yaml"],
    );
    assert!(synth.status.success(), "{}", stderr(&synth));
    // The RoNIN pattern takes the subject before the last '_': this stays subject s02's.
    let sequence = "s02_<img src=x onerror=window.xss1=1>";
    std::fs::rename(
        dir.path().join("data/s02_w1"),
        dir.path().join("data").join(sequence),
    )
    .unwrap();
    let label = r"^(.+)_[^_]+$|<script>window.xss2=1</script>";
    write(
        dir.path(),
        "x.yaml",
        &format!(
            "name: x\nbase:\n  dataset: {{ format: ronin, root: data, seen_subjects: 2 }}\n\
             \x20 preprocess: {{ train_step: 20, eval_step: 50 }}\n\
             \x20 model: {{ name: r_tcn, preset: tiny }}\n\
             \x20 train: {{ epochs: 2, batch_size: 32 }}\n\
             axes:\n  dataset.subject_pattern: ['^(.+)_[^_]+$', '{label}']\n"
        ),
    );
    // Real training: the mock executor makes up its sequence names.
    let run = ctin_exp(dir.path(), &["run", "x.yaml"]);
    assert!(run.status.success(), "{}", stderr(&run));
    let report = dir.path().join("reports/x");
    let mut pages = 0;
    for entry in std::fs::read_dir(&report).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "html" || e == "svg") {
            let text = std::fs::read_to_string(&path).unwrap();
            for raw in ["<img src=x", "<script>window.xss2"] {
                assert!(
                    !text.contains(raw),
                    "{} holds {raw} unescaped",
                    path.display()
                );
            }
            pages += 1;
        }
    }
    assert!(pages > 1, "the report has a page and figures");
    let mut browser = Browser::start(program);
    browser.open(&report.join("index.html"));
    let seen = browser.evaluate(
        "JSON.stringify({ ran: [window.xss1, window.xss2].filter(x => x !== undefined).length, \
         text: document.body.innerText, images: document.querySelectorAll('img[onerror]').length })",
    );
    assert_eq!(seen["ran"], 0, "injected script ran");
    assert_eq!(seen["images"], 0, "an injected element was created");
    let text = seen["text"].as_str().unwrap();
    assert!(
        text.contains("<script>window.xss2=1</script>"),
        "the label is shown as text"
    );
    assert!(
        text.contains(sequence),
        "the sequence name is shown as text"
    );
}
