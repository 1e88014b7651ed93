//! Data: the [`Sequence`] every source produces, the synthetic pedestrian source, splits, and the
//! windows that models train and are evaluated on.

pub mod sequence;
pub mod split;
pub mod synthetic;
pub mod windows;

pub use sequence::Sequence;
pub use split::{DatasetSplits, TestGroup};
