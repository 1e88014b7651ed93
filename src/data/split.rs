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
