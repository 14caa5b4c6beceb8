//! Why a log row was rejected. Every rejected row is kept (rejected.csv) with its file, line and one of these.

use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum RejectReason {
    /// The file has no usable header: it is not a VIMS log in the configured layout.
    NotALog(String),
    /// A row with another number of fields than the header.
    WrongFieldCount {
        expected: usize,
        found: usize,
    },
    /// The file's last line ends without a newline and lacks fields: the export was cut off.
    TruncatedLastLine {
        expected: usize,
        found: usize,
    },
    EmptyField {
        column: &'static str,
    },
    NotANumber {
        column: &'static str,
        value: String,
    },
    OutOfRange {
        column: &'static str,
        value: f64,
        limit: String,
    },
    BadTimestamp(String),
    NonexistentLocalTime(String),
    BadPayloadStatus(String),
    UnknownEquipment(String),
    SiteMismatch {
        found: String,
        expected: String,
    },
    /// Earlier than the truck's previous accepted sample.
    TimeBackwards {
        previous: String,
        /// The same, ms (the incident layer's clock-jump finding).
        previous_ms: i64,
    },
    /// Identical to an accepted row of the same truck and time.
    Duplicate,
    /// More samples of one truck at one millisecond than [`crate::check::MAX_AT_ONE_TIME`]: no logger
    /// writes that many, and each is compared with the others for the duplicate rule.
    Crowded {
        limit: usize,
    },
    /// Further ahead of the truck's previous accepted sample than `validation.max_forward_jump_s`: a
    /// broken clock (or a hostile sender) that must not become the truck's new time.
    TimeJump {
        previous: String,
        ahead_s: f64,
        limit_s: f64,
    },
    /// A truck's first row in a file that the file's own rows contradict (`against` says which): the
    /// truck's next rows, which agree with each other and lie further from it than
    /// `validation.max_forward_jump_s`; or, where those do not settle it, the file's rows before it
    /// (it is that far ahead of them) or the file's next rows. A far-future or far-past row from a
    /// broken clock, which would otherwise become the truck's time or hold its file back in the merge.
    /// Counted as `time_jump`.
    TimeApart {
        against: &'static str,
        /// The time of the row it is measured from (the first of the next rows, or the latest before).
        other: String,
        /// How far this row is ahead of it, seconds (negative: behind it).
        ahead_s: f64,
        limit_s: f64,
    },
    /// The compressed file's data is damaged from here on (garbage after its last member, a member cut
    /// short, a bad checksum): its rows up to here are read, the rest is not.
    DamagedCompression(String),
    /// Longer than `log.max_record_bytes`: not read whole (its first bytes are kept).
    RecordTooLong {
        bytes: u64,
        limit: usize,
    },
}

impl RejectReason {
    /// A stable short code, for counting and for the `reason_code` column.
    pub fn code(&self) -> &'static str {
        match self {
            RejectReason::NotALog(_) => "not_a_log",
            RejectReason::RecordTooLong { .. } => "record_too_long",
            RejectReason::DamagedCompression(_) => "damaged_compression",
            RejectReason::WrongFieldCount { .. } => "wrong_field_count",
            RejectReason::TruncatedLastLine { .. } => "truncated_last_line",
            RejectReason::EmptyField { .. } => "empty_field",
            RejectReason::NotANumber { .. } => "not_a_number",
            RejectReason::OutOfRange { .. } => "out_of_range",
            RejectReason::BadTimestamp(_) => "bad_timestamp",
            RejectReason::NonexistentLocalTime(_) => "nonexistent_local_time",
            RejectReason::BadPayloadStatus(_) => "bad_payload_status",
            RejectReason::UnknownEquipment(_) => "unknown_equipment",
            RejectReason::SiteMismatch { .. } => "site_mismatch",
            RejectReason::TimeBackwards { .. } => "time_backwards",
            RejectReason::Duplicate => "duplicate_row",
            RejectReason::Crowded { .. } => "too_many_at_one_time",
            RejectReason::TimeJump { .. } | RejectReason::TimeApart { .. } => "time_jump",
        }
    }
}

impl fmt::Display for RejectReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RejectReason::NotALog(why) => write!(f, "not a VIMS log: {why}"),
            RejectReason::DamagedCompression(why) => write!(
                f,
                "the compressed data is damaged from here on ({why}); the rows before are read"
            ),
            RejectReason::RecordTooLong { bytes, limit } => write!(
                f,
                "the row is {bytes} bytes, longer than log.max_record_bytes = {limit}; only its start is kept"
            ),
            RejectReason::WrongFieldCount { expected, found } => {
                write!(f, "expected {expected} fields, found {found}")
            }
            RejectReason::TruncatedLastLine { expected, found } => write!(
                f,
                "last line is cut off (no newline, {found} of {expected} fields)"
            ),
            RejectReason::EmptyField { column } => write!(f, "`{column}` is empty"),
            RejectReason::NotANumber { column, value } => {
                write!(f, "`{column}` is not a finite number: `{value}`")
            }
            RejectReason::OutOfRange {
                column,
                value,
                limit,
            } => {
                // Rounded to 3 decimals; a huge value in exponent form (1e308, not inf, not 309 digits).
                if value.abs() < 1e15 {
                    let shown = (value * 1000.0).round() / 1000.0;
                    write!(f, "`{column}` = {shown} is impossible ({limit})")
                } else {
                    write!(f, "`{column}` = {value:e} is impossible ({limit})")
                }
            }
            RejectReason::BadTimestamp(v) => write!(
                f,
                "timestamp `{v}` is not `YYYY-MM-DD HH:MM:SS[.fff][Z|+HH:MM]`"
            ),
            RejectReason::NonexistentLocalTime(v) => {
                write!(
                    f,
                    "local time `{v}` does not exist in the site time zone (DST gap)"
                )
            }
            RejectReason::BadPayloadStatus(v) => write!(f, "unknown payload status `{v}`"),
            RejectReason::UnknownEquipment(v) => {
                write!(f, "equipment `{v}` is not in the configured fleet")
            }
            RejectReason::SiteMismatch { found, expected } => {
                write!(f, "site `{found}` is not the configured site `{expected}`")
            }
            RejectReason::TimeBackwards { previous, .. } => write!(
                f,
                "time goes backwards for this truck (previous accepted sample at {previous})"
            ),
            RejectReason::Duplicate => write!(f, "duplicate of an accepted row"),
            RejectReason::Crowded { limit } => write!(
                f,
                "the truck has {limit} accepted samples at this millisecond already, the most there may be"
            ),
            RejectReason::TimeJump {
                previous,
                ahead_s,
                limit_s,
            } => write!(
                f,
                "time jumps {ahead_s:.0} s ahead of this truck's previous accepted sample at {previous} \
                 (validation.max_forward_jump_s = {limit_s:.0})"
            ),
            RejectReason::TimeApart {
                against,
                other,
                ahead_s,
                limit_s,
            } => write!(
                f,
                "time is {:.0} s {} {against} (at {other}; validation.max_forward_jump_s = {limit_s:.0})",
                ahead_s.abs(),
                if *ahead_s >= 0.0 { "ahead of" } else { "behind" },
            ),
        }
    }
}
