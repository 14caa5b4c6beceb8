//! Ingest: turn logs (and live streams) into batches of [`haulmon_core::sample::StrutSample`] in SI units.

pub mod check;
pub mod csv;
pub mod file_order;
pub mod merge;
pub mod records;
pub mod reject;
pub mod source;
pub mod timestamp;

pub use merge::{Item, LogMerge, Next, RejectedRow};
pub use reject::RejectReason;
