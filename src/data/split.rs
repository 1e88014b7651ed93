//! Train / validation / test splits by sequence, and seen / unseen test groups by subject.

use super::Sequence;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// Which of the split functions below a dataset's settings select: the one place that decides
/// (`data::prepare::split_data` splits by it, `plan` describes it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SplitRule<'a> {
    /// RoNIN-style lists in this folder (`dataset.split_lists`), a partial copy allowed or not.
    Lists { folder: &'a str, partial: bool },
    /// OxIOD's own Train.txt / Test.txt under this root (`dataset.official_split`).
    OxiodLists { root: &'a str },
    /// 8:1:1 by sequence over the seen subjects; the others are the unseen group.
    BySubject,
}

impl<'a> SplitRule<'a> {
    pub fn of(dataset: &'a crate::spec::DatasetSpec) -> Self {
        match (&dataset.split_lists, dataset.official_split, &dataset.root) {
            (Some(folder), ..) => SplitRule::Lists {
                folder,
                partial: dataset.split_lists_partial,
            },
            (None, true, Some(root)) => SplitRule::OxiodLists { root },
            _ => SplitRule::BySubject,
        }
    }

    /// The rule in words, for `plan`.
    pub fn describe(&self, dataset: &crate::spec::DatasetSpec) -> String {
        match self {
            SplitRule::Lists { folder, .. } => format!("the lists in {folder}"),
            SplitRule::OxiodLists { .. } => {
                "OxIOD's Train.txt / Test.txt, groups without them 8:1:1".to_string()
            }
            SplitRule::BySubject if dataset.root.is_none() => format!(
                "8:1:1 by sequence, subjects after the first {} unseen",
                dataset.seen_subjects
            ),
            SplitRule::BySubject if dataset.unseen_subjects.is_empty() => {
                "8:1:1 by sequence, no unseen subjects".to_string()
            }
            SplitRule::BySubject => format!(
                "8:1:1 by sequence, unseen subjects {}",
                dataset.unseen_subjects.join(", ")
            ),
        }
    }
}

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

/// A split that its list files refuse.
#[derive(Debug, thiserror::Error)]
pub enum SplitError {
    #[error("{}: failed to read: {source}", file.display())]
    Read {
        file: std::path::PathBuf,
        source: std::io::Error,
    },
    /// A list file's line that names no recording (or one named twice).
    #[error("{}:{line}: {message}", file.display())]
    Listed {
        file: std::path::PathBuf,
        line: usize,
        message: String,
    },
    /// The lists (or the folder they should be in) leave a split without training or
    /// validation sequences.
    #[error("{}: {message}", folder.display())]
    Unusable {
        folder: std::path::PathBuf,
        message: String,
    },
}

/// Splits sequences of `seen` subjects 8:1:1 by sequence (shuffled with `seed`, at least one in
/// each part), and puts every sequence of the other subjects in the unseen test group. Fails
/// with fewer than three seen sequences.
pub fn split_by_subject(sequences: Vec<Sequence>, seen: &[String], seed: u64) -> DatasetSplits {
    let (seen_sequences, unseen): (Vec<_>, Vec<_>) = sequences
        .into_iter()
        .partition(|s| seen.contains(&s.subject));
    assert!(
        seen_sequences.len() >= 3,
        "split needs at least three seen sequences (checked at plan time)"
    );
    let (train, val, test_seen) = split_8_1_1(seen_sequences, seed);
    DatasetSplits {
        train,
        val,
        test: with_unseen(test_seen, unseen),
    }
}

/// Sequences shuffled with `seed` (from name order) and split 8:1:1: at least one in validation
/// and test where there are three or more, all in training below that.
fn split_8_1_1(
    mut sequences: Vec<Sequence>,
    seed: u64,
) -> (Vec<Sequence>, Vec<Sequence>, Vec<Sequence>) {
    sequences.sort_by(|a, b| a.name.cmp(&b.name));
    sequences.shuffle(&mut StdRng::seed_from_u64(seed));
    let n = sequences.len();
    if n < 3 {
        return (sequences, Vec::new(), Vec::new());
    }
    let n_val = ((n as f64 * 0.1).round() as usize).max(1);
    let n_test = ((n as f64 * 0.1).round() as usize).max(1);
    let n_train = n - n_val - n_test;
    let mut rest = sequences.split_off(n_train);
    let test = rest.split_off(n_val);
    (sequences, rest, test)
}

/// The test split: the seen test sequences, then the unseen ones, each group in name order.
fn with_unseen(mut seen: Vec<Sequence>, mut unseen: Vec<Sequence>) -> Vec<(TestGroup, Sequence)> {
    seen.sort_by(|a, b| a.name.cmp(&b.name));
    unseen.sort_by(|a, b| a.name.cmp(&b.name));
    seen.into_iter()
        .map(|s| (TestGroup::Seen, s))
        .chain(unseen.into_iter().map(|s| (TestGroup::Unseen, s)))
        .collect()
}

/// The list files of OxIOD's own split, in each group folder of the distribution.
pub const OXIOD_LIST_FILES: [&str; 2] = ["Train.txt", "Test.txt"];

/// OxIOD's list files under `root`: (group folder name, 0 for Train.txt / 1 for Test.txt, path),
/// sorted by group. Used to split and to fingerprint alike.
pub fn oxiod_list_files(root: &std::path::Path) -> Vec<(String, usize, std::path::PathBuf)> {
    let mut groups: Vec<std::path::PathBuf> = std::fs::read_dir(root)
        .into_iter()
        .flatten()
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|path| path.is_dir())
        .collect();
    groups.sort();
    let mut found = Vec::new();
    for group_dir in groups {
        let group = group_dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        for (part, file) in OXIOD_LIST_FILES.iter().enumerate() {
            let path = group_dir.join(file);
            if path.is_file() {
                found.push((group.clone(), part, path));
            }
        }
    }
    found
}

/// OxIOD's own split (`dataset.official_split`): each group folder (`handheld`, `pocket`, …)
/// that holds `Train.txt` / `Test.txt` lists its training and test recordings, one a line, as
/// `dataN` (every `imuK` of that folder) or `dataN/syn/imuK.csv` / `dataN/imuK.csv`. OxIOD has
/// no validation list: a ninth of the listed training sequences (seeded, at least one) is
/// validation, the paper's 8:1 of train to validation. Groups without lists are split 8:1:1 by
/// sequence; sequences of unseen subjects (`dataset.unseen_subjects`, e.g. the `multi users`
/// group's users) form the unseen test group; a recording listed but missing is refused with
/// the list file and line; one a group's lists leave out is left out.
///
/// (Long: OxIOD's split rules (lists, unlisted groups, unseen subjects, the validation share)
/// applied in one pass, in the order the dataset's documentation gives them.)
pub fn split_by_oxiod_lists(
    sequences: Vec<Sequence>,
    root: &std::path::Path,
    seen: &[String],
    seed: u64,
) -> Result<DatasetSplits, SplitError> {
    // Every recording by name, so that a list may name any of them; an unseen subject's stays
    // in the unseen group whatever a list says of it.
    let mut by_name: std::collections::BTreeMap<String, Sequence> =
        sequences.into_iter().map(|s| (s.name.clone(), s)).collect();
    let mut listed_groups = std::collections::BTreeSet::new();
    let mut unseen: Vec<Sequence> = Vec::new();
    let mut parts: [Vec<Sequence>; 2] = [Vec::new(), Vec::new()];
    for (group, part, path) in oxiod_list_files(root) {
        let text = std::fs::read_to_string(&path).map_err(|source| SplitError::Read {
            file: path.clone(),
            source,
        })?;
        listed_groups.insert(group.clone());
        for (line, entry) in text.lines().enumerate() {
            let entry = entry.trim().trim_end_matches('/');
            if entry.is_empty() || entry.starts_with('#') {
                continue;
            }
            let names = oxiod_entry_names(&group, entry, &by_name);
            if names.is_empty() {
                return Err(SplitError::Listed {
                    file: path,
                    line: line + 1,
                    message: format!(
                        "{entry:?} names no recording of {group:?} in the dataset (or it is \
                         listed twice)"
                    ),
                });
            }
            for name in names {
                let sequence = by_name.remove(&name).expect("matched above");
                if seen.contains(&sequence.subject) {
                    parts[part].push(sequence);
                } else {
                    unseen.push(sequence);
                }
            }
        }
    }
    if listed_groups.is_empty() {
        return Err(SplitError::Unusable {
            folder: root.to_path_buf(),
            message: "dataset.official_split found no group folder with Train.txt or Test.txt \
                      (expected the distribution's own folder, e.g. `Oxford Inertial Odometry \
                      Dataset`, as dataset.root; or official_split: false for an 8:1:1 split)"
                .into(),
        });
    }
    let (rest, unseen_rest): (Vec<_>, Vec<_>) = by_name
        .into_values()
        .partition(|s| seen.contains(&s.subject));
    unseen.extend(unseen_rest);
    // Groups without lists: 8:1:1 by sequence. Sequences a group's lists leave out: unused.
    let unlisted: Vec<Sequence> = rest
        .into_iter()
        .filter(|s| !listed_groups.contains(oxiod_group(&s.name)))
        .collect();
    let (train_rest, val_rest, test_rest) = split_8_1_1(unlisted, seed);
    let [listed_train, listed_test] = parts;
    let (mut val, mut train): (Vec<_>, Vec<_>) = {
        let mut listed = listed_train;
        listed.sort_by(|a, b| a.name.cmp(&b.name));
        listed.shuffle(&mut StdRng::seed_from_u64(seed));
        let n_val = if listed.is_empty() {
            0
        } else {
            (listed.len() / 9).max(1).min(listed.len() - 1)
        };
        let train = listed.split_off(n_val);
        (listed, train)
    };
    train.extend(train_rest);
    val.extend(val_rest);
    let mut test_seen = listed_test;
    test_seen.extend(test_rest);
    if train.is_empty() || val.is_empty() {
        return Err(SplitError::Unusable {
            folder: root.to_path_buf(),
            message: "OxIOD's lists and groups leave no training or no validation sequence".into(),
        });
    }
    Ok(DatasetSplits {
        train,
        val,
        test: with_unseen(test_seen, unseen),
    })
}

/// The group folder of an OxIOD sequence name (`handheld-data1_imu2` → `handheld`).
fn oxiod_group(name: &str) -> &str {
    name.split('-').next().unwrap_or(name)
}

/// The sequence names one list entry of `group` stands for: `dataN` (all of that folder's),
/// `dataN/imuK.csv` or `dataN/syn/imuK.csv` (one); none for an entry that names nothing.
fn oxiod_entry_names(
    group: &str,
    entry: &str,
    available: &std::collections::BTreeMap<String, Sequence>,
) -> Vec<String> {
    let parts: Vec<&str> = entry.split('/').filter(|p| !p.is_empty()).collect();
    let folder = parts.first().copied().unwrap_or(entry);
    let file = parts
        .last()
        .filter(|_| parts.len() > 1)
        .and_then(|f| f.strip_suffix(".csv"));
    let prefix = format!("{group}-{folder}_");
    let names: Vec<String> = match file {
        Some(stem) => {
            let name = format!("{prefix}{stem}");
            available
                .contains_key(&name)
                .then_some(name)
                .into_iter()
                .collect()
        }
        None => available
            .keys()
            .filter(|n| n.starts_with(&prefix))
            .cloned()
            .collect(),
    };
    names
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
/// is refused with the list file and line, unless `partial` (`dataset.split_lists_partial`: a
/// copy that holds part of the dataset), when it is passed over. Missing list files are empty
/// lists, but train and validation must each have a sequence.
pub fn split_by_lists(
    sequences: Vec<Sequence>,
    folder: &std::path::Path,
    partial: bool,
) -> Result<DatasetSplits, SplitError> {
    let mut by_name: std::collections::BTreeMap<String, Sequence> =
        sequences.into_iter().map(|s| (s.name.clone(), s)).collect();
    let mut parts: [Vec<(Option<TestGroup>, Sequence)>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    let mut listed = std::collections::BTreeSet::new();
    for (file, group, part) in LIST_FILES {
        let path = folder.join(file);
        let text = match std::fs::read_to_string(&path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(source) => return Err(SplitError::Read { file: path, source }),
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
            let Some(sequence) = by_name.remove(name) else {
                // A name listed twice is refused even in a partial copy: it is a broken list,
                // not a missing recording.
                if partial && !listed.contains(name) {
                    continue;
                }
                return Err(SplitError::Listed {
                    file: path,
                    line: line + 1,
                    message: format!(
                        "no sequence {name:?} in the dataset (or it is listed twice); \
                         dataset.split_lists_partial: true passes over names a partial copy lacks"
                    ),
                });
            };
            listed.insert(name.to_string());
            parts[part].push((group, sequence));
        }
    }
    let [train, val, test] = parts;
    if train.is_empty() || val.is_empty() {
        return Err(SplitError::Unusable {
            folder: folder.to_path_buf(),
            message: "list_train.txt and list_val.txt must each name at least one sequence".into(),
        });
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
