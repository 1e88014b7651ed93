//! Train / validation / test splits by sequence, and seen / unseen test groups by subject.

use super::Sequence;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// Which test group a sequence belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TestGroup {
    /// Subjects that also appear in train/val.
    Seen,
    /// Subjects never trained on.
    Unseen,
}

impl TestGroup {
    pub fn name(self) -> &'static str {
        match self {
            TestGroup::Seen => "seen",
            TestGroup::Unseen => "unseen",
        }
    }
}

/// A dataset divided for one run.
#[derive(Debug, Clone)]
pub struct DatasetSplits {
    pub train: Vec<Sequence>,
    pub val: Vec<Sequence>,
    pub test: Vec<(TestGroup, Sequence)>,
}

/// Splits sequences of `seen` subjects 8:1:1 by sequence (shuffled with `seed`, at least one in
/// each part), and puts every sequence of the other subjects in the unseen test group. Fails
/// with fewer than three seen sequences.
pub fn split_by_subject(
    sequences: Vec<Sequence>,
    seen: &[String],
    seed: u64,
) -> Result<DatasetSplits, String> {
    let (mut seen_sequences, unseen): (Vec<_>, Vec<_>) = sequences
        .into_iter()
        .partition(|s| seen.contains(&s.subject));
    seen_sequences.sort_by(|a, b| a.name.cmp(&b.name));
    seen_sequences.shuffle(&mut StdRng::seed_from_u64(seed));
    let n = seen_sequences.len();
    let n_val = ((n as f64 * 0.1).round() as usize).max(1);
    let n_test = ((n as f64 * 0.1).round() as usize).max(1);
    let n_train = n.saturating_sub(n_val + n_test);
    assert!(
        n_train >= 1,
        "split needs at least three seen sequences (checked at plan time)"
    );
    let mut rest = seen_sequences.split_off(n_train);
    let test_seen = rest.split_off(n_val);
    let mut test: Vec<(TestGroup, Sequence)> = test_seen
        .into_iter()
        .map(|s| (TestGroup::Seen, s))
        .collect();
    test.sort_by(|a, b| a.1.name.cmp(&b.1.name));
    let mut unseen = unseen;
    unseen.sort_by(|a, b| a.name.cmp(&b.name));
    test.extend(unseen.into_iter().map(|s| (TestGroup::Unseen, s)));
    Ok(DatasetSplits {
        train: seen_sequences,
        val: rest,
        test,
    })
}

/// The RoNIN list files a `split_lists` folder holds, and where each puts its sequences.
pub const LIST_FILES: [(&str, Option<TestGroup>, usize); 4] = [
    ("list_train.txt", None, 0),
    ("list_val.txt", None, 1),
    ("list_test_seen.txt", Some(TestGroup::Seen), 2),
    ("list_test_unseen.txt", Some(TestGroup::Unseen), 2),
];

/// Splits by RoNIN-style list files in `folder`: one sequence name per line (blank lines and
/// `#` comments ignored). Sequences not listed are left out; a listed name that does not exist
/// is refused with the list file and line. Missing list files are empty lists, but train and
/// validation must each have a sequence.
pub fn split_by_lists(
    sequences: Vec<Sequence>,
    folder: &std::path::Path,
) -> Result<DatasetSplits, String> {
    let mut by_name: std::collections::BTreeMap<String, Sequence> =
        sequences.into_iter().map(|s| (s.name.clone(), s)).collect();
    let mut parts: [Vec<(Option<TestGroup>, Sequence)>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for (file, group, part) in LIST_FILES {
        let path = folder.join(file);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(format!("{}: failed to read: {e}", path.display())),
        };
        for (line, name) in text.lines().enumerate() {
            let name = name.split('#').next().unwrap_or_default().trim();
            if name.is_empty() {
                continue;
            }
            // RoNIN's lists may carry a folder prefix or a trailing slash: match the last component.
            let name = name
                .trim_end_matches('/')
                .rsplit('/')
                .next()
                .unwrap_or(name);
            let sequence = by_name.remove(name).ok_or_else(|| {
                format!(
                    "{}:{}: no sequence {name:?} in the dataset (or it is listed twice)",
                    path.display(),
                    line + 1
                )
            })?;
            parts[part].push((group, sequence));
        }
    }
    let [train, val, test] = parts;
    if train.is_empty() || val.is_empty() {
        return Err(format!(
            "{}: list_train.txt and list_val.txt must each name at least one sequence",
            folder.display()
        ));
    }
    Ok(DatasetSplits {
        train: train.into_iter().map(|(_, s)| s).collect(),
        val: val.into_iter().map(|(_, s)| s).collect(),
        test: test
            .into_iter()
            .map(|(g, s)| (g.expect("test lists carry a group"), s))
            .collect(),
    })
}
