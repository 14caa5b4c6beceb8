//! Log timestamps to UTC milliseconds.
//!
//! VIMS exports carry local wall-clock time without an offset. We parse the civil time by hand (it is on the
//! hot path: one timestamp per row) and convert with the site's IANA time zone, caching the UTC offset per
//! local hour because offsets change at most a few times a year. Accepted forms:
//! `YYYY-MM-DD HH:MM:SS[.fff…]` (space or `T`), optionally followed by `Z` or `±HH:MM` / `±HHMM`, which then
//! wins over the configured zone.

use haulmon_core::time::days_from_civil;
use jiff::tz::{AmbiguousOffset, TimeZone};

/// Why a timestamp was not accepted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TimestampError {
    /// Not of the accepted form.
    Malformed,
    /// A local time that the clocks skipped (spring-forward gap).
    Nonexistent,
}

pub struct TimestampParser {
    tz: TimeZone,
    /// (local hour bucket, offset seconds) of the last hour whose offset is the same throughout.
    cached: Option<(i64, i64)>,
    /// The last date text (`YYYY-MM-DD`) and its day number: consecutive rows share the date.
    last_date: Option<([u8; 10], i64)>,
    /// The text up to the minute (`YYYY-MM-DD HH:MM`) of the last zone-converted timestamp and the UTC
    /// milliseconds at that minute's start, set only within an hour of constant offset (`cached`).
    /// Rows come every couple of seconds, so most share their minute with the row before.
    last_minute: Option<([u8; 16], i64)>,
    /// The UTC milliseconds of the last zone-converted timestamp (of the minute's first row on the
    /// minute cache's path): it resolves a repeated local time.
    last_utc_ms: Option<i64>,
}

/// A local time's UTC offset (seconds): one, or two in the autumn fold (first and second occurrence).
enum Offset {
    One(i64),
    Fold { before: i64, after: i64 },
}

impl TimestampParser {
    pub fn new(tz: TimeZone) -> Self {
        TimestampParser {
            tz,
            cached: None,
            last_date: None,
            last_minute: None,
            last_utc_ms: None,
        }
    }

    /// Parse a timestamp field into UTC milliseconds since the epoch.
    pub fn parse_ms(&mut self, s: &[u8]) -> Result<i64, TimestampError> {
        let s = trim(s);
        if let (Some((prefix, minute_utc_ms)), Some(head)) = (&self.last_minute, s.get(..16)) {
            if head == prefix {
                // `last_utc_ms` is left at this minute's first row (the hot path stays a load and an
                // add): a minute off is nothing against the hour between a fold's two occurrences.
                if let Some(ms) = seconds_and_millis(&s[16..]) {
                    return Ok(minute_utc_ms + ms);
                }
            }
        }
        let civil = parse_civil(s, &mut self.last_date)?;
        let local_ms = civil.local_ms;
        if let Some(offset_s) = civil.explicit_offset_s {
            return Ok(local_ms - offset_s * 1000);
        }
        let local_s = local_ms.div_euclid(1000);
        let bucket = local_s.div_euclid(3600);
        if let Some((b, off)) = self.cached {
            if b == bucket {
                // The whole hour has this offset, so the whole minute does.
                let minute_local_ms = local_ms - local_ms.rem_euclid(60_000);
                self.last_minute = s
                    .get(..16)
                    .and_then(|h| h.try_into().ok())
                    .map(|h| (h, minute_local_ms - off * 1000));
                self.last_utc_ms = Some(local_ms - off * 1000);
                return Ok(local_ms - off * 1000);
            }
        }
        let utc_ms = match self.offset_at(local_s)? {
            Offset::One(off) => {
                // Cache only hours whose offset is the same at both ends and unambiguous throughout.
                let start = bucket * 3600;
                if let (Ok(Offset::One(a)), Ok(Offset::One(b))) =
                    (self.offset_at(start), self.offset_at(start + 3599))
                {
                    if a == b && a == off {
                        self.cached = Some((bucket, off));
                    }
                }
                local_ms - off * 1000
            }
            // The clocks went back, and this local time came twice: the occurrence nearer the
            // previous row's time, so a log in time order runs through the repeated hour twice (first
            // pass, second pass) instead of its second pass landing on the first one's times. With no
            // row before it, the first occurrence.
            Offset::Fold { before, after } => {
                let (first, second) = (local_ms - before * 1000, local_ms - after * 1000);
                match self.last_utc_ms {
                    Some(prev) if (second - prev).abs() < (first - prev).abs() => second,
                    _ => first,
                }
            }
        };
        self.last_utc_ms = Some(utc_ms);
        Ok(utc_ms)
    }

    /// UTC offset in seconds for a local civil time given as seconds since 1970-01-01T00:00 local.
    fn offset_at(&self, local_s: i64) -> Result<Offset, TimestampError> {
        let dt = civil_from_local_seconds(local_s).ok_or(TimestampError::Malformed)?;
        match self.tz.to_ambiguous_timestamp(dt).offset() {
            AmbiguousOffset::Unambiguous { offset } => Ok(Offset::One(offset.seconds() as i64)),
            AmbiguousOffset::Fold { before, after } => Ok(Offset::Fold {
                before: before.seconds() as i64,
                after: after.seconds() as i64,
            }),
            AmbiguousOffset::Gap { .. } => Err(TimestampError::Nonexistent),
        }
    }
}

/// `:SS` or `:SS.f…` and nothing after it (an explicit offset takes the full parser): milliseconds into the
/// minute, with [`parse_civil`]'s fraction rule ([`fraction_ms`]).
fn seconds_and_millis(rest: &[u8]) -> Option<i64> {
    let [b':', s1, s2, tail @ ..] = rest else {
        return None;
    };
    let (s1, s2) = (s1.wrapping_sub(b'0'), s2.wrapping_sub(b'0'));
    if s1 > 5 || s2 > 9 {
        return None;
    }
    let ms = (s1 as i64 * 10 + s2 as i64) * 1000;
    match tail {
        [] => Some(ms),
        [b'.', frac @ ..] => match fraction_ms(frac) {
            (f, digits) if digits > 0 && digits == frac.len() => Some(ms + f),
            _ => None,
        },
        _ => None,
    }
}

/// The leading digits of a fraction of a second as milliseconds (digits past the third are read and
/// ignored), and how many digits there were.
fn fraction_ms(frac: &[u8]) -> (i64, usize) {
    let mut ms = 0;
    let mut scale = 100;
    let mut digits = 0;
    for &b in frac.iter().take_while(|b| b.is_ascii_digit()) {
        ms += (b - b'0') as i64 * scale;
        scale /= 10;
        digits += 1;
    }
    (ms, digits)
}

struct Civil {
    local_ms: i64,
    explicit_offset_s: Option<i64>,
}

/// `s` without leading and trailing ASCII whitespace. Nearly every field has none, which two byte
/// tests tell inline; only the rest takes the scan.
#[inline]
pub(crate) fn trim(s: &[u8]) -> &[u8] {
    match (s.first(), s.last()) {
        (Some(a), Some(b)) if !a.is_ascii_whitespace() && !b.is_ascii_whitespace() => s,
        _ => trim_ends(s),
    }
}

#[cold]
fn trim_ends(s: &[u8]) -> &[u8] {
    s.trim_ascii()
}

fn digits(s: &[u8], at: usize, n: usize) -> Result<i64, TimestampError> {
    let part = s.get(at..at + n).ok_or(TimestampError::Malformed)?;
    let mut v = 0i64;
    for &b in part {
        if !b.is_ascii_digit() {
            return Err(TimestampError::Malformed);
        }
        v = v * 10 + (b - b'0') as i64;
    }
    Ok(v)
}

fn expect(s: &[u8], at: usize, what: &[u8]) -> Result<(), TimestampError> {
    match s.get(at) {
        Some(b) if what.contains(b) => Ok(()),
        _ => Err(TimestampError::Malformed),
    }
}

fn parse_civil(s: &[u8], last_date: &mut Option<([u8; 10], i64)>) -> Result<Civil, TimestampError> {
    let date_text: Option<[u8; 10]> = s.get(..10).and_then(|d| d.try_into().ok());
    let days = match (date_text, *last_date) {
        (Some(d), Some((prev, days))) if d == prev => days,
        _ => {
            let year = digits(s, 0, 4)?;
            expect(s, 4, b"-")?;
            let month = digits(s, 5, 2)?;
            expect(s, 7, b"-")?;
            let day = digits(s, 8, 2)?;
            if !(1..=12).contains(&month) || day < 1 || day > days_in_month(year, month) {
                return Err(TimestampError::Malformed);
            }
            let days = days_from_civil(year, month, day);
            if let Some(d) = date_text {
                *last_date = Some((d, days));
            }
            days
        }
    };
    expect(s, 10, b" T")?;
    let hour = digits(s, 11, 2)?;
    expect(s, 13, b":")?;
    let minute = digits(s, 14, 2)?;
    expect(s, 16, b":")?;
    let second = digits(s, 17, 2)?;
    if hour > 23 || minute > 59 || second > 59 {
        return Err(TimestampError::Malformed);
    }
    let mut i = 19;
    let mut millis = 0i64;
    if s.get(i) == Some(&b'.') {
        let (ms, digits) = fraction_ms(&s[i + 1..]);
        if digits == 0 {
            return Err(TimestampError::Malformed);
        }
        millis = ms;
        i += 1 + digits;
    }
    let explicit_offset_s = match s.get(i) {
        None => None,
        Some(b'Z') | Some(b'z') if i + 1 == s.len() => Some(0),
        Some(&sign @ (b'+' | b'-')) => {
            let oh = digits(s, i + 1, 2)?;
            let om = if s.get(i + 3) == Some(&b':') {
                if s.len() != i + 6 {
                    return Err(TimestampError::Malformed);
                }
                digits(s, i + 4, 2)?
            } else {
                if s.len() != i + 5 {
                    return Err(TimestampError::Malformed);
                }
                digits(s, i + 3, 2)?
            };
            if oh > 18 || om > 59 {
                return Err(TimestampError::Malformed);
            }
            let off = oh * 3600 + om * 60;
            Some(if sign == b'-' { -off } else { off })
        }
        Some(_) => return Err(TimestampError::Malformed),
    };
    let local_s = days * 86_400 + hour * 3600 + minute * 60 + second;
    Ok(Civil {
        local_ms: local_s * 1000 + millis,
        explicit_offset_s,
    })
}

fn is_leap(y: i64) -> bool {
    (y % 4 == 0 && y % 100 != 0) || y % 400 == 0
}

fn days_in_month(y: i64, m: i64) -> i64 {
    match m {
        1 | 3 | 5 | 7 | 8 | 10 | 12 => 31,
        4 | 6 | 9 | 11 => 30,
        _ if is_leap(y) => 29,
        _ => 28,
    }
}

fn civil_from_local_seconds(local_s: i64) -> Option<jiff::civil::DateTime> {
    let days = local_s.div_euclid(86_400);
    let secs = local_s.rem_euclid(86_400);
    let date = jiff::civil::Date::new(1970, 1, 1)
        .ok()?
        .checked_add(jiff::Span::new().days(days))
        .ok()?;
    Some(date.at(
        (secs / 3600) as i8,
        ((secs / 60) % 60) as i8,
        (secs % 60) as i8,
        0,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parser(tz: &str) -> TimestampParser {
        TimestampParser::new(TimeZone::get(tz).unwrap())
    }

    /// The inline fast path gives what a scan from both ends gives, with and without whitespace at either end.
    #[test]
    fn trim_matches_the_scan() {
        for s in [
            &b""[..],
            b" ",
            b"\t \r",
            b"x",
            b" x",
            b"x ",
            b"\tKUC\t",
            b"7263.6",
            b" 7263.6",
            b"2019-07-01 06:03:14.166 ",
            b"a b",
        ] {
            let scanned = match s.iter().position(|b| !b.is_ascii_whitespace()) {
                Some(start) => {
                    let end = s.iter().rposition(|b| !b.is_ascii_whitespace()).unwrap();
                    &s[start..=end]
                }
                None => &b""[..],
            };
            assert_eq!(trim(s), scanned, "{:?}", String::from_utf8_lossy(s));
        }
    }

    #[test]
    fn utc_parse_matches_known_epoch() {
        let mut p = parser("UTC");
        // 2019-07-01T06:00:00Z = 1561960800 s
        assert_eq!(
            p.parse_ms(b"2019-07-01 06:00:00").unwrap(),
            1_561_960_800_000
        );
        assert_eq!(
            p.parse_ms(b"2019-07-01T06:00:00.25").unwrap(),
            1_561_960_800_250
        );
    }

    #[test]
    fn zone_and_explicit_offsets_agree() {
        let mut p = parser("America/Denver"); // MDT = UTC-6 in July
        let local = p.parse_ms(b"2019-07-01 00:00:00").unwrap();
        let explicit = p.parse_ms(b"2019-07-01T00:00:00-06:00").unwrap();
        let z = p.parse_ms(b"2019-07-01T06:00:00Z").unwrap();
        assert_eq!(local, explicit);
        assert_eq!(local, z);
        // Winter: MST = UTC-7
        let jan = p.parse_ms(b"2019-01-01 00:00:00").unwrap();
        assert_eq!(jan, p.parse_ms(b"2019-01-01T07:00:00Z").unwrap());
    }

    #[test]
    fn dst_gap_is_rejected_and_a_fold_alone_takes_the_first_occurrence() {
        let mut p = parser("America/Denver");
        // 2019-03-10 02:30 local never happened.
        assert_eq!(
            p.parse_ms(b"2019-03-10 02:30:00"),
            Err(TimestampError::Nonexistent)
        );
        // 2019-11-03 01:30 happened twice; the first is MDT (UTC-6).
        assert_eq!(
            p.parse_ms(b"2019-11-03 01:30:00").unwrap(),
            p.parse_ms(b"2019-11-03T07:30:00Z").unwrap()
        );
    }

    /// A log in local time through the autumn fold (America/Denver, 2019-11-03: 02:00 MDT became 01:00
    /// MST), a row every 10 s: the repeated hour comes twice in the log, and its second pass must get
    /// the second occurrence's times. At 8111aae both passes got the first occurrence, and the second
    /// pass (360 rows a truck) was rejected as `time_backwards`. A row a second out of order in the
    /// first pass stays in the first pass.
    #[test]
    fn the_repeated_autumn_hour_is_resolved_from_the_rows_order() {
        let mut p = parser("America/Denver");
        let mut local = Vec::new();
        for s in (30 * 60..2 * 3600).step_by(10) {
            local.push(s); // 00:30:00 to 01:59:50, the first time
        }
        for s in (3600..2 * 3600).step_by(10) {
            local.push(s); // 01:00:00 to 01:59:50 again
        }
        for s in (2 * 3600..=2 * 3600 + 30 * 60).step_by(10) {
            local.push(s);
        }
        let text = |s: i64| {
            format!(
                "2019-11-03 {:02}:{:02}:{:02}",
                s / 3600,
                s / 60 % 60,
                s % 60
            )
        };
        // 00:30 MDT is 06:30 UTC.
        let start = p.parse_ms(b"2019-11-03T06:30:00Z").unwrap();
        for (i, &s) in local.iter().enumerate() {
            let got = p.parse_ms(text(s).as_bytes()).unwrap();
            assert_eq!(got, start + i as i64 * 10_000, "{}", text(s));
        }
        // Jitter in the first pass: 01:30:00, then 01:29:59, then on.
        let mut p = parser("America/Denver");
        let first = |t: &str| parser("America/Denver").parse_ms(t.as_bytes()).unwrap();
        for t in [
            "2019-11-03 00:59:50",
            "2019-11-03 01:30:00",
            "2019-11-03 01:29:59",
            "2019-11-03 01:30:10",
        ] {
            assert_eq!(p.parse_ms(t.as_bytes()).unwrap(), first(t), "{t}");
        }
    }

    #[test]
    fn the_minute_cache_gives_what_a_fresh_parser_gives() {
        // A day across the autumn fold, every 7.3 s, with some forms the fast path must refuse.
        let mut cached = parser("America/Denver");
        for i in 0..12_000 {
            let ms = i * 7_300;
            let (h, m, sec, milli) = (ms / 3_600_000, ms / 60_000 % 60, ms / 1000 % 60, ms % 1000);
            let mut texts = vec![
                format!("2019-11-03 {h:02}:{m:02}:{sec:02}.{milli:03}"),
                format!("2019-11-03 {h:02}:{m:02}:{sec:02}"),
                format!("2019-11-03T{h:02}:{m:02}:{sec:02}.{milli:03}1"),
            ];
            if i % 5 == 0 {
                texts.push(format!("2019-11-03 {h:02}:{m:02}:{sec:02}Z"));
                texts.push(format!("2019-11-03 {h:02}:{m:02}:{sec:02}+02:00"));
                texts.push(format!("2019-11-03 {h:02}:{m:02}:{sec:02}."));
                texts.push(format!("2019-11-03 {h:02}:{m:02}:6{sec}"));
            }
            for t in texts {
                let want = parser("America/Denver").parse_ms(t.as_bytes());
                assert_eq!(cached.parse_ms(t.as_bytes()), want, "{t}");
            }
        }
    }

    #[test]
    fn malformed_timestamps_are_errors_not_panics() {
        let mut p = parser("UTC");
        for bad in [
            &b""[..],
            b"2019-07-01",
            b"2019-13-01 00:00:00",
            b"2019-02-29 00:00:00",
            b"2019-07-01 24:00:00",
            b"2019-07-01 00:00:00.",
            b"2019-07-01 00:00:00+5",
            b"hello world, not a time",
            b"\xff\xfe\x00",
        ] {
            assert!(
                p.parse_ms(bad).is_err(),
                "{:?}",
                String::from_utf8_lossy(bad)
            );
        }
    }

    #[test]
    fn days_from_civil_matches_jiff_over_centuries() {
        for (y, m, d) in [
            (1970, 1, 1),
            (2000, 2, 29),
            (2019, 7, 31),
            (2100, 3, 1),
            (1969, 12, 31),
        ] {
            let ours = days_from_civil(y, m, d);
            let date = jiff::civil::Date::new(y as i16, m as i8, d as i8).unwrap();
            let epoch = jiff::civil::Date::new(1970, 1, 1).unwrap();
            let theirs = (date - epoch).get_days() as i64;
            assert_eq!(ours, theirs, "{y}-{m}-{d}");
        }
    }
}
