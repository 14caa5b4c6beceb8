//! Calendar arithmetic and the RFC 3339 form every output writes times in.

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's `days_from_civil`).
pub fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The proleptic Gregorian date (year, month, day) of a day since 1970-01-01: the inverse of
/// [`days_from_civil`] (H. Hinnant's `civil_from_days`).
pub fn civil_from_days(days: i64) -> (i64, i64, i64) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(month <= 2), month, day)
}

/// Format UTC milliseconds as RFC 3339 (`2019-07-01T12:00:00.500Z`), for outputs.
pub fn format_utc_ms(ms: i64) -> String {
    match jiff::Timestamp::from_millisecond(ms) {
        Ok(ts) => format!("{ts:.3}"),
        Err(_) => format!("{ms}ms"),
    }
}

/// UTC milliseconds of an RFC 3339 time that people or files give (`2019-07-02T06:00:00Z`,
/// `2019-07-02T14:00:00.250+08:00`), None when it is not one. The form is checked here, field by field
/// against RFC 3339's grammar (section 5.6: hours 00–23 in the time and in the offset, minutes 00–59,
/// seconds 00–60, a fraction of 1 to 9 digits, `T`, `t` or a space between date and time, `Z`, `z` or
/// a numeric offset with its colon), and the calendar by jiff: jiff's own parser takes more than RFC
/// 3339 (offsets to ±25:59:59, offsets without a colon or with seconds, a time without seconds, a
/// bracketed time zone), and a time with an offset of +25:00 is a typing error, not a time.
/// A fraction finer than a millisecond is cut to the millisecond (toward the past).
pub fn parse_rfc3339_ms(text: &str) -> Option<i64> {
    if !rfc3339_form(text.as_bytes()) {
        return None;
    }
    let t = text.parse::<jiff::Timestamp>().ok()?;
    Some(t.as_millisecond())
}

/// `text` has RFC 3339's `date-time` form (the calendar aside: 2019-02-30 has the form).
fn rfc3339_form(s: &[u8]) -> bool {
    // Two digits at `at` no greater than `max`.
    let two = |at: usize, max: u8| -> bool {
        match s.get(at..at + 2) {
            Some([a, b]) if a.is_ascii_digit() && b.is_ascii_digit() => {
                (a - b'0') * 10 + (b - b'0') <= max
            }
            _ => false,
        }
    };
    let byte = |at: usize| s.get(at).copied();
    let date = s.len() >= 19
        && s[..4].iter().all(u8::is_ascii_digit)
        && byte(4) == Some(b'-')
        && two(5, 12)
        && s[5..7] != *b"00"
        && byte(7) == Some(b'-')
        && two(8, 31)
        && s[8..10] != *b"00"
        && matches!(byte(10), Some(b'T' | b't' | b' '))
        && two(11, 23)
        && byte(13) == Some(b':')
        && two(14, 59)
        && byte(16) == Some(b':')
        && two(17, 60);
    if !date {
        return false;
    }
    let mut at = 19;
    if byte(at) == Some(b'.') {
        let digits = s[at + 1..]
            .iter()
            .take_while(|c| c.is_ascii_digit())
            .count();
        if !(1..=9).contains(&digits) {
            return false;
        }
        at += 1 + digits;
    }
    match &s[at..] {
        [b'Z' | b'z'] => true,
        [b'+' | b'-', ..] if s.len() == at + 6 => {
            two(at + 1, 23) && byte(at + 3) == Some(b':') && two(at + 4, 59)
        }
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_times_are_read_as_jiff_reads_them() {
        for (text, ms) in [
            ("2019-07-02T06:00:00Z", 1_562_047_200_000),
            ("2019-07-02t06:00:00z", 1_562_047_200_000),
            ("2019-07-02 06:00:00Z", 1_562_047_200_000),
            ("2019-07-02T14:00:00.250+08:00", 1_562_047_200_250),
            ("2019-07-02T06:00:00.2509+00:00", 1_562_047_200_250),
            ("2019-07-01T23:00:00-07:00", 1_562_047_200_000),
            ("2019-07-02T06:00:00-00:00", 1_562_047_200_000),
            ("2019-07-02T06:00:00.123456789Z", 1_562_047_200_123),
            ("2020-02-29T00:00:00Z", 1_582_934_400_000),
            ("1970-01-01T00:00:00Z", 0),
        ] {
            assert_eq!(parse_rfc3339_ms(text), Some(ms), "{text}");
        }
    }

    #[test]
    fn what_rfc3339_does_not_allow_is_no_time_though_jiff_takes_some_of_it() {
        for text in [
            "2019-07-02T06:00:00+25:00",
            "2019-07-02T06:00:00+24:00",
            "2019-07-02T06:00:00-24:30",
            "2019-07-02T06:00:00+08:60",
            "2019-07-02T06:00:00+0800",
            "2019-07-02T06:00:00+08",
            "2019-07-02T06:00:00+08:00:00",
            "2019-07-02T06:00Z",
            "2019-07-02T24:00:00Z",
            "2019-07-02T06:60:00Z",
            "2019-07-02T06:00:61Z",
            "2019-07-02T06:00:00",
            "2019-07-02T06:00:00.Z",
            "2019-07-02T06:00:00.1234567890Z",
            "2019-07-02T06:00:00Z[Europe/Paris]",
            "2019-07-02T06:00:00ZZ",
            "2019-13-02T06:00:00Z",
            "2019-00-02T06:00:00Z",
            "2019-07-00T06:00:00Z",
            "2019-02-30T06:00:00Z",
            "2019-07-02X06:00:00Z",
            "+2019-07-02T06:00:00Z",
            "20190702T060000Z",
            "2019-07-02T06:00:00Z ",
            " 2019-07-02T06:00:00Z",
            "",
            "2019-07-02T06:00:00.５Z",
        ] {
            assert_eq!(parse_rfc3339_ms(text), None, "{text:?}");
        }
    }

    /// Every string of the RFC's form jiff reads, read the same: random fields in and out of range
    /// (a seeded generator, no crate), compared with jiff where the form holds.
    #[test]
    fn random_rfc3339_times_agree_with_jiff_and_their_form() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = |n: u64| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x % n
        };
        let mut taken = 0;
        for _ in 0..20_000 {
            let (mo, d, h, mi, s) = (next(14), next(33), next(26), next(62), next(62));
            let (oh, om) = (next(27), next(62));
            let frac = ["", ".5", ".250", ".123456789"][next(4) as usize];
            let utc = next(3);
            let zone = match utc {
                0 => "Z".to_string(),
                1 => format!("+{oh:02}:{om:02}"),
                _ => format!("-{oh:02}:{om:02}"),
            };
            let y = 1970 + next(60);
            let text = format!("{y}-{mo:02}-{d:02}T{h:02}:{mi:02}:{s:02}{frac}{zone}");
            let in_range = (1..=12).contains(&mo)
                && (1..=31).contains(&d)
                && h <= 23
                && mi <= 59
                && s <= 60
                && (utc == 0 || (oh <= 23 && om <= 59));
            let ours = parse_rfc3339_ms(&text);
            let jiff = text
                .parse::<jiff::Timestamp>()
                .ok()
                .map(|t| t.as_millisecond());
            if in_range {
                assert_eq!(ours, jiff, "{text}");
                taken += usize::from(ours.is_some());
            } else {
                assert_eq!(ours, None, "{text}");
            }
        }
        assert!(taken > 1_000, "only {taken} times in range");
    }
}
