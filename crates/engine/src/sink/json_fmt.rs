//! A small, allocation-free JSON object writer for the recorder's hot path: fixed decimals per field
//! (the inputs carry 0.1 kPa, so more digits would be noise that also compresses badly), NaN as null.

pub struct JsonObject<'a> {
    buf: &'a mut Vec<u8>,
    first: bool,
}

impl<'a> JsonObject<'a> {
    pub fn begin(buf: &'a mut Vec<u8>) -> JsonObject<'a> {
        buf.push(b'{');
        JsonObject { buf, first: true }
    }

    fn key(&mut self, key: &str) {
        if !self.first {
            self.buf.push(b',');
        }
        self.first = false;
        self.buf.push(b'"');
        self.buf.extend_from_slice(key.as_bytes());
        self.buf.extend_from_slice(b"\":");
    }

    /// A key known to need no escaping (ASCII letters, digits, `_`) and a string value likewise.
    pub fn plain_str(&mut self, key: &str, value: &str) {
        self.key(key);
        self.buf.push(b'"');
        self.buf.extend_from_slice(value.as_bytes());
        self.buf.push(b'"');
    }

    pub fn int(&mut self, key: &str, value: i64) {
        self.key(key);
        self.buf
            .extend_from_slice(itoa::Buffer::new().format(value).as_bytes());
    }

    /// `value` rounded to `decimals` places (0..=6); non-finite values are written as null.
    pub fn fixed(&mut self, key: &str, value: f64, decimals: u32) {
        self.key(key);
        write_fixed(self.buf, value, decimals);
    }

    pub fn end(self) {
        self.buf.push(b'}');
    }
}

pub fn write_fixed(buf: &mut Vec<u8>, value: f64, decimals: u32) {
    const SCALE: [f64; 7] = [1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6];
    let decimals = decimals.min(6);
    let scaled = (value * SCALE[decimals as usize]).round();
    if !scaled.is_finite() || scaled.abs() >= 9.0e15 {
        if value.is_finite() {
            // Too large for the integer path: fall back to the shortest round-trip form.
            buf.extend_from_slice(ryu::Buffer::new().format(value).as_bytes());
        } else {
            buf.extend_from_slice(b"null");
        }
        return;
    }
    let n = scaled as i64;
    if n < 0 {
        buf.push(b'-');
    }
    let mag = n.unsigned_abs();
    let div = SCALE[decimals as usize] as u64;
    let mut ib = itoa::Buffer::new();
    buf.extend_from_slice(ib.format(mag / div).as_bytes());
    if decimals > 0 {
        buf.push(b'.');
        let frac = mag % div;
        let s = ib.format(frac);
        for _ in s.len()..decimals as usize {
            buf.push(b'0');
        }
        buf.extend_from_slice(s.as_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(v: f64, d: u32) -> String {
        let mut b = Vec::new();
        write_fixed(&mut b, v, d);
        String::from_utf8(b).unwrap()
    }

    #[test]
    fn fixed_decimals_round_and_parse_back() {
        assert_eq!(f(8000.14, 1), "8000.1");
        assert_eq!(f(-0.04, 1), "0.0");
        assert_eq!(f(-12.345, 2), "-12.35");
        assert_eq!(f(1.509434, 4), "1.5094");
        assert_eq!(f(0.00005, 4), "0.0001");
        assert_eq!(f(7.0, 0), "7");
        assert_eq!(f(f64::NAN, 2), "null");
        assert_eq!(f(1e300, 2), "1e300");
    }

    #[test]
    fn object_is_valid_json() {
        let mut b = Vec::new();
        let mut o = JsonObject::begin(&mut b);
        o.plain_str("load_state", "loaded");
        o.int("time_ms", -5);
        o.fixed("lf_kpa", 8000.05, 1);
        o.fixed("x_m", f64::NAN, 1);
        o.end();
        let v: serde_json::Value = serde_json::from_slice(&b).unwrap();
        assert_eq!(v["time_ms"], -5);
        assert_eq!(v["lf_kpa"], 8000.1);
        assert!(v["x_m"].is_null());
    }
}
