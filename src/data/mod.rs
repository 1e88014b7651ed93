//! Data: the [`Sequence`] every source produces (the synthetic pedestrian source, loaders for
//! the RoNIN, RIDI, ASL, OxIOD and IDOL layouts), validation, splits, and the windows that models train and are
//! evaluated on.

pub mod asl;
pub mod cache;
pub mod decoder_panic;
pub mod files;
pub mod formats;
pub mod idol;
pub mod oxiod;
pub mod perturb;
pub mod prepare;
pub mod ridi;
pub mod ronin;
pub mod sequence;
pub mod source;
pub mod split;
pub mod summary;
pub mod synthetic;
pub mod validate;
pub mod windows;

pub use sequence::Sequence;
pub use split::{DatasetSplits, TestGroup};
pub use validate::DataError;
