//! The binary encoding of analysis state for the live daemon's snapshots (docs/LIVE.md, "Snapshots").
//!
//! A snapshot must bring back the analyzers bit for bit, or a restart would not give the alerts and
//! reports a replay gives. Hence a small encoding of our own instead of serde: the report structs that
//! also hold state serialise for people (fields skipped, enums untagged), which is the wrong shape for a
//! snapshot, and [`snapshot_fields!`] builds each state type back with a struct literal, so a field added
//! to a state type and forgotten here is a compile error, not a silently reset counter.
//!
//! Encoding: unsigned integers as LEB128 (most histogram bins and counters are small), signed ones
//! zig-zagged first, floats as their IEEE bits (NaN and infinities included), lengths as unsigned
//! integers checked against the bytes left before anything is allocated. Integrity (a checksum) and
//! versioning are the container's job, not this module's.

use std::collections::{BTreeMap, BTreeSet};

use crate::sample::{LoadState, Position, StrutSample};

/// A snapshot that does not decode: cut short, or a value out of its type's range.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("snapshot does not decode: {0}")]
pub struct SnapError(pub String);

/// Where decoding is in a snapshot's bytes.
pub struct Reader<'a> {
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    pub fn new(bytes: &'a [u8]) -> Reader<'a> {
        Reader { bytes }
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.bytes.len()
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], SnapError> {
        if n > self.bytes.len() {
            return Err(SnapError(format!(
                "{n} bytes wanted, {} left",
                self.bytes.len()
            )));
        }
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }

    fn varint(&mut self) -> Result<u64, SnapError> {
        let mut v: u64 = 0;
        for shift in (0..64).step_by(7) {
            let b = self.take(1)?[0];
            v |= ((b & 0x7f) as u64) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(SnapError("an integer longer than 64 bits".into()))
    }

    /// A length of `min_item_bytes`-byte items, checked against the bytes left.
    fn len(&mut self, min_item_bytes: usize) -> Result<usize, SnapError> {
        let n = self.varint()?;
        if n.saturating_mul(min_item_bytes.max(1) as u64) > self.bytes.len() as u64 {
            return Err(SnapError(format!(
                "a length of {n} with {} bytes left",
                self.bytes.len()
            )));
        }
        Ok(n as usize)
    }
}

/// A value that goes into a snapshot and comes back equal, bit for bit.
pub trait Snap: Sized {
    fn save(&self, out: &mut Vec<u8>);
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError>;
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

macro_rules! unsigned {
    ($($t:ty),*) => {$(
        impl Snap for $t {
            fn save(&self, out: &mut Vec<u8>) {
                put_varint(out, *self as u64);
            }
            fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
                let v = r.varint()?;
                <$t>::try_from(v).map_err(|_| SnapError(format!("{v} is out of range for {}", stringify!($t))))
            }
        }
    )*};
}
unsigned!(u8, u16, u32, u64, usize);

macro_rules! signed {
    ($($t:ty),*) => {$(
        impl Snap for $t {
            fn save(&self, out: &mut Vec<u8>) {
                let v = *self as i64;
                put_varint(out, ((v << 1) ^ (v >> 63)) as u64);
            }
            fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
                let z = r.varint()?;
                let v = ((z >> 1) as i64) ^ -((z & 1) as i64);
                <$t>::try_from(v).map_err(|_| SnapError(format!("{v} is out of range for {}", stringify!($t))))
            }
        }
    )*};
}
signed!(i8, i32, i64);

impl Snap for u128 {
    fn save(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        Ok(u128::from_le_bytes(r.take(16)?.try_into().expect("16")))
    }
}

impl Snap for f64 {
    fn save(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_bits().to_le_bytes());
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        Ok(f64::from_bits(u64::from_le_bytes(
            r.take(8)?.try_into().expect("8"),
        )))
    }
}

impl Snap for f32 {
    fn save(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_bits().to_le_bytes());
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        Ok(f32::from_bits(u32::from_le_bytes(
            r.take(4)?.try_into().expect("4"),
        )))
    }
}

impl Snap for bool {
    fn save(&self, out: &mut Vec<u8>) {
        out.push(*self as u8);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        match r.take(1)?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(SnapError(format!("{b} is no bool"))),
        }
    }
}

impl Snap for String {
    fn save(&self, out: &mut Vec<u8>) {
        put_varint(out, self.len() as u64);
        out.extend_from_slice(self.as_bytes());
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let n = r.len(1)?;
        String::from_utf8(r.take(n)?.to_vec())
            .map_err(|_| SnapError("a string is not UTF-8".into()))
    }
}

impl<T: Snap> Snap for Option<T> {
    fn save(&self, out: &mut Vec<u8>) {
        match self {
            None => out.push(0),
            Some(v) => {
                out.push(1);
                v.save(out);
            }
        }
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        match r.take(1)?[0] {
            0 => Ok(None),
            1 => Ok(Some(T::load(r)?)),
            b => Err(SnapError(format!("{b} is no option tag"))),
        }
    }
}

/// A sequence: its length, then its items in order (`Vec` and `VecDeque` alike).
fn save_seq<'a, T: Snap + 'a>(items: impl ExactSizeIterator<Item = &'a T>, out: &mut Vec<u8>) {
    put_varint(out, items.len() as u64);
    for v in items {
        v.save(out);
    }
}

fn load_seq<T: Snap, C: FromIterator<T>>(r: &mut Reader<'_>) -> Result<C, SnapError> {
    let n = r.len(1)?;
    (0..n).map(|_| T::load(r)).collect()
}

impl<T: Snap> Snap for Vec<T> {
    fn save(&self, out: &mut Vec<u8>) {
        save_seq(self.iter(), out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        load_seq(r)
    }
}

impl<T: Snap> Snap for std::collections::VecDeque<T> {
    fn save(&self, out: &mut Vec<u8>) {
        save_seq(self.iter(), out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        load_seq(r)
    }
}

impl<A: Snap, B: Snap, C: Snap> Snap for (A, B, C) {
    fn save(&self, out: &mut Vec<u8>) {
        self.0.save(out);
        self.1.save(out);
        self.2.save(out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        Ok((A::load(r)?, B::load(r)?, C::load(r)?))
    }
}

impl<A: Snap, B: Snap, C: Snap, D: Snap> Snap for (A, B, C, D) {
    fn save(&self, out: &mut Vec<u8>) {
        self.0.save(out);
        self.1.save(out);
        self.2.save(out);
        self.3.save(out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        Ok((A::load(r)?, B::load(r)?, C::load(r)?, D::load(r)?))
    }
}

impl<T: Snap, const N: usize> Snap for [T; N] {
    fn save(&self, out: &mut Vec<u8>) {
        for v in self {
            v.save(out);
        }
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let items: Vec<T> = (0..N).map(|_| T::load(r)).collect::<Result<_, _>>()?;
        Ok(items
            .try_into()
            .unwrap_or_else(|_| unreachable!("N items were read")))
    }
}

impl<A: Snap, B: Snap> Snap for (A, B) {
    fn save(&self, out: &mut Vec<u8>) {
        self.0.save(out);
        self.1.save(out);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        Ok((A::load(r)?, B::load(r)?))
    }
}

impl<T: Snap + Ord> Snap for BTreeSet<T> {
    fn save(&self, out: &mut Vec<u8>) {
        put_varint(out, self.len() as u64);
        for v in self {
            v.save(out);
        }
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let n = r.len(1)?;
        (0..n).map(|_| T::load(r)).collect()
    }
}

impl<K: Snap + Ord, V: Snap> Snap for BTreeMap<K, V> {
    fn save(&self, out: &mut Vec<u8>) {
        put_varint(out, self.len() as u64);
        for (k, v) in self {
            k.save(out);
            v.save(out);
        }
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        let n = r.len(2)?;
        (0..n).map(|_| Ok((K::load(r)?, V::load(r)?))).collect()
    }
}

/// Implement [`Snap`] for a struct by its fields, in order. Every field must be named: the struct
/// literal that loads it does not compile otherwise.
#[macro_export]
macro_rules! snapshot_fields {
    ($t:ty { $($f:ident),* $(,)? }) => {
        impl $crate::snapshot::Snap for $t {
            fn save(&self, out: &mut Vec<u8>) {
                $( $crate::snapshot::Snap::save(&self.$f, out); )*
            }
            fn load(r: &mut $crate::snapshot::Reader<'_>) -> Result<Self, $crate::snapshot::SnapError> {
                Ok(Self { $( $f: $crate::snapshot::Snap::load(r)?, )* })
            }
        }
    };
}

impl Snap for LoadState {
    fn save(&self, out: &mut Vec<u8>) {
        out.push(*self as u8);
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        match r.take(1)?[0] {
            0 => Ok(LoadState::Empty),
            1 => Ok(LoadState::Loaded),
            b => Err(SnapError(format!("{b} is no load state"))),
        }
    }
}

impl Snap for Position {
    fn save(&self, out: &mut Vec<u8>) {
        match *self {
            Position::None => out.push(0),
            Position::Grid { x_m, y_m, z_m } => {
                out.push(1);
                (x_m, y_m).save(out);
                z_m.save(out);
            }
            Position::Geodetic { lat_deg, lon_deg } => {
                out.push(2);
                (lat_deg, lon_deg).save(out);
            }
        }
    }
    fn load(r: &mut Reader<'_>) -> Result<Self, SnapError> {
        Ok(match r.take(1)?[0] {
            0 => Position::None,
            1 => {
                let (x_m, y_m) = Snap::load(r)?;
                Position::Grid {
                    x_m,
                    y_m,
                    z_m: Snap::load(r)?,
                }
            }
            2 => {
                let (lat_deg, lon_deg) = Snap::load(r)?;
                Position::Geodetic { lat_deg, lon_deg }
            }
            b => return Err(SnapError(format!("{b} is no position kind"))),
        })
    }
}

snapshot_fields!(StrutSample {
    time_ms,
    service_hours_h,
    pos_a,
    pos_b,
    pos_c,
    strut_kpa,
    speed_mps,
    payload_t,
    truck,
    gear,
    load_state,
    position_kind,
    _reserved,
});

/// A list of exactly `n` items (one per truck, per segment): a snapshot of another fleet or site is
/// refused instead of indexed out of bounds.
pub fn load_exactly<T: Snap>(
    r: &mut Reader<'_>,
    n: usize,
    what: &str,
) -> Result<Vec<T>, SnapError> {
    let v: Vec<T> = Snap::load(r)?;
    if v.len() != n {
        return Err(SnapError(format!("{} {what}, {n} expected", v.len())));
    }
    Ok(v)
}

/// Encode one value.
pub fn to_bytes<T: Snap>(v: &T) -> Vec<u8> {
    let mut out = Vec::new();
    v.save(&mut out);
    out
}

/// Decode one value that must use all of `bytes`.
pub fn from_bytes<T: Snap>(bytes: &[u8]) -> Result<T, SnapError> {
    let mut r = Reader::new(bytes);
    let v = T::load(&mut r)?;
    if r.remaining() != 0 {
        return Err(SnapError(format!(
            "{} bytes left after the end",
            r.remaining()
        )));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<T: Snap + std::fmt::Debug>(v: T) -> T {
        from_bytes(&to_bytes(&v)).unwrap()
    }

    #[test]
    fn values_come_back_bit_for_bit() {
        for v in [0u64, 1, 127, 128, u64::MAX] {
            assert_eq!(round_trip(v), v);
        }
        for v in [0i64, -1, 1, i64::MIN, i64::MAX] {
            assert_eq!(round_trip(v), v);
        }
        for v in [0.0f64, -0.0, 1e-300, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(round_trip(v).to_bits(), v.to_bits());
        }
        assert!(round_trip(f64::NAN).is_nan());
        assert_eq!(round_trip(u128::MAX - 7), u128::MAX - 7);
        let m: BTreeMap<String, Vec<Option<(i8, f32)>>> =
            BTreeMap::from([("a".into(), vec![None, Some((-3, 2.5))])]);
        assert_eq!(round_trip(m.clone()), m);
        let p = Position::Grid {
            x_m: 1.0,
            y_m: -2.0,
            z_m: None,
        };
        assert_eq!(round_trip(p), p);
        let s = StrutSample {
            time_ms: 1_561_960_800_000,
            strut_kpa: [1.0, 2.0, 3.0, 4.0],
            gear: -2,
            ..Default::default()
        };
        assert_eq!(round_trip(s), s);
    }

    #[test]
    fn damage_is_an_error_not_an_allocation() {
        // A length of 2^62 items with nothing after it.
        let mut b = Vec::new();
        put_varint(&mut b, 1 << 62);
        assert!(from_bytes::<Vec<u64>>(&b).is_err());
        assert!(from_bytes::<Vec<u64>>(&[0xff; 11]).is_err());
        assert!(from_bytes::<u8>(&to_bytes(&300u64)).is_err());
        assert!(from_bytes::<bool>(&[2]).is_err());
        assert!(from_bytes::<u64>(&[1, 0]).is_err(), "bytes after the end");
    }
}
