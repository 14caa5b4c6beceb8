//! The log rows' text, written into a byte buffer without `format!`: the standard float formatting with a
//! precision (`{:.1}`) takes the exact decimal expansion of every value, and was a third of `haulmon
//! synth`'s time. These writers give the very bytes `format!` gives (the synth output is byte-identical
//! for a seed), falling back to it where the fast path cannot decide.

use std::io::Write as _;

use crate::gen_log::civil_add_days;

/// Append `v` as `format!("{v:.1}")` writes it.
///
/// Fast path: s = |v| x 10 in floating point is within half an ulp of the exact product, so when its
/// fractional part is clearly away from one half (by 10 x that error) the exact value rounds the same
/// way as s. Ties and near-ties (and huge or non-finite values) go to `format!`, which rounds the exact
/// decimal expansion.
pub fn push_tenths(buf: &mut Vec<u8>, v: f64) {
    let a = v.abs();
    if a < 1e14 {
        let s = a * 10.0;
        let whole = s.floor();
        // Exact: s and its floor lie on the same ulp grid (s < 2^53).
        let frac = s - whole;
        if (frac - 0.5).abs() > s * 1e-15 {
            let n = whole as u64 + u64::from(frac > 0.5);
            if v.is_sign_negative() {
                buf.push(b'-');
            }
            buf.extend_from_slice(itoa::Buffer::new().format(n / 10).as_bytes());
            buf.push(b'.');
            buf.push(b'0' + (n % 10) as u8);
            return;
        }
    }
    let _ = write!(buf, "{v:.1}");
}

/// Append an integer.
pub fn push_int(buf: &mut Vec<u8>, v: i64) {
    buf.extend_from_slice(itoa::Buffer::new().format(v).as_bytes());
}

fn push_padded(buf: &mut Vec<u8>, v: u32, width: usize) {
    let mut digits = itoa::Buffer::new();
    let d = digits.format(v);
    buf.extend(std::iter::repeat_n(b'0', width.saturating_sub(d.len())));
    buf.extend_from_slice(d.as_bytes());
}

/// Append local time `t_ms` after midnight of `start` as `YYYY-MM-DD hh:mm:ss.mmm`.
pub fn push_local_time(buf: &mut Vec<u8>, start: (i32, u32, u32), t_ms: i64) {
    let days = t_ms.div_euclid(86_400_000);
    let ms = t_ms.rem_euclid(86_400_000) as u32;
    let (y, m, d) = civil_add_days(start, days.max(0) as u32);
    let s = ms / 1000;
    if (0..=9999).contains(&y) {
        push_padded(buf, y as u32, 4);
    } else {
        let _ = write!(buf, "{y:04}");
    }
    for (sep, v, width) in [
        (b'-', m, 2),
        (b'-', d, 2),
        (b' ', s / 3600, 2),
        (b':', (s / 60) % 60, 2),
        (b':', s % 60, 2),
        (b'.', ms % 1000, 3),
    ] {
        buf.push(sep);
        push_padded(buf, v, width);
    }
}

/// [`push_local_time`] as a string.
pub fn local_text(start: (i32, u32, u32), t_ms: i64) -> String {
    let mut buf = Vec::with_capacity(23);
    push_local_time(&mut buf, start, t_ms);
    String::from_utf8(buf).expect("ASCII")
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_models::rng::Rng;

    fn tenths(v: f64) -> String {
        let mut b = Vec::new();
        push_tenths(&mut b, v);
        String::from_utf8(b).unwrap()
    }

    /// `format!` is the oracle: random values over every magnitude the logs hold, both signs, ties and
    /// near-ties, zeros and non-finite values.
    #[test]
    fn tenths_are_what_format_writes() {
        let mut rng = Rng::new(7);
        let mut values: Vec<f64> = vec![
            0.0,
            -0.0,
            0.05,
            0.25,
            0.35,
            0.45,
            -0.05,
            -0.04,
            0.95,
            9.95,
            99.95,
            1.25,
            2.5,
            1e13,
            9.99e13,
            1e14,
            1e15,
            1e300,
            -1e300,
            f64::MIN_POSITIVE,
            5e-324,
            f64::NAN,
            f64::INFINITY,
            -f64::INFINITY,
            8499.95,
            16.45,
            1420.0,
        ];
        for _ in 0..200_000 {
            let mag = 10f64.powf(rng.uniform() * 8.0 - 2.0);
            let sign = if rng.uniform() < 0.3 { -1.0 } else { 1.0 };
            values.push(sign * mag);
            // Decimal ties and their neighbours: k/10 + 0.05, one ulp either side.
            let tie = (rng.uniform() * 1e6).floor() / 10.0 + 0.05;
            values.extend([tie, tie.next_up(), tie.next_down(), -tie]);
        }
        for v in values {
            assert_eq!(tenths(v), format!("{v:.1}"), "{v:e}");
        }
    }

    #[test]
    fn local_times_are_what_format_writes() {
        let mut rng = Rng::new(3);
        for _ in 0..20_000 {
            let t = (rng.uniform() * 400.0 * 86_400_000.0) as i64;
            let (y, m, d) = civil_add_days((2019, 7, 1), (t / 86_400_000) as u32);
            let ms = t % 86_400_000;
            let s = ms / 1000;
            let want = format!(
                "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}.{:03}",
                s / 3600,
                (s / 60) % 60,
                s % 60,
                ms % 1000
            );
            assert_eq!(local_text((2019, 7, 1), t), want);
        }
        assert_eq!(
            local_text((2019, 12, 31), 86_400_000),
            "2020-01-01 00:00:00.000"
        );
    }
}
