//! The accepted-sample journal: the daemon's source of truth across crashes.
//!
//! Every batch the daemon accepts is appended here *before* it is analysed. The analyzers are deterministic
//! functions of the sample sequence, so after a crash (kill -9 included) the daemon replays the journal
//! through fresh analyzers and gets back exactly the state it had: alerts that were derived but not yet
//! written are written then, and alerts already in alerts.jsonl are recognised by their stable id and not
//! written twice.
//!
//! Layout (host byte order; a local file, not a transfer format):
//! - file header, 32 bytes: magic `HMJRNL\0\x01`, record size (u32, 72), reserved (u32), fleet hash (u64),
//!   reserved (u64). The fleet hash ties the file to the fleet table the `truck` indices refer to.
//! - blocks: magic `0x4A4D4842` (u32), sample count n (u32), CRC-32 (u32) of everything after it in the
//!   block, samples the batch had as received, rejected ones included (u32), publisher id (u128), [`BatchHeader::seq`] (u64), [`BatchHeader::samples_before`]
//!   (u64), then n × 72-byte [`StrutSample`] records.
//!
//! A block cut short or failing its CRC ends the journal: it can only be the tail of a write that a crash
//! interrupted, so it is truncated away (those samples were never acknowledged as accepted).

use std::fs::{File, OpenOptions};
use std::io::{BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::BatchHeader;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::StrutSample;

const FILE_MAGIC: &[u8; 8] = b"HMJRNL\0\x01";
const FILE_HEADER: usize = 32;
const BLOCK_MAGIC: u32 = 0x4A4D_4842;
const BLOCK_HEADER: usize = 48;
const RECORD: usize = std::mem::size_of::<StrutSample>();

/// Where a journaled batch came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlockMeta {
    pub publisher: u128,
    /// Samples in the batch as received (the block holds the accepted ones).
    pub received: u32,
    pub seq: u64,
    pub samples_before: u64,
}

/// What opening found.
#[derive(Debug, Default, Clone, Copy)]
pub struct Recovered {
    pub blocks: u64,
    pub samples: u64,
    /// Bytes of an interrupted last write that were cut off.
    pub truncated_bytes: u64,
}

pub struct Journal {
    file: File,
    path: PathBuf,
    pub blocks: u64,
    pub samples: u64,
    scratch: Vec<u8>,
}

/// A stable hash of the fleet table (FNV-1a over ids and models), so a journal is never read against
/// another fleet's truck indices.
pub fn fleet_hash(fleet: &Fleet) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for (i, id) in fleet.trucks.iter().enumerate() {
        for b in id
            .bytes()
            .chain([0])
            .chain(fleet.model_name_of(i as u32).bytes())
            .chain([0])
        {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

fn samples_as_bytes(s: &[StrutSample]) -> &[u8] {
    // SAFETY: StrutSample is repr(C), 72 bytes with no padding (asserted in sample.rs), plain numbers only.
    unsafe { std::slice::from_raw_parts(s.as_ptr().cast::<u8>(), std::mem::size_of_val(s)) }
}

fn err(path: &Path, what: &str, e: std::io::Error) -> super::LiveError {
    super::LiveError::Io(format!("journal {}: {what}: {e}", path.display()))
}

impl Journal {
    /// Open (or create) the journal, handing every intact block to `each` in order, and truncate an
    /// interrupted tail.
    pub fn open(
        path: &Path,
        fleet_hash: u64,
        mut each: impl FnMut(BlockMeta, &[StrutSample]),
    ) -> Result<(Journal, Recovered), super::LiveError> {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| err(path, "cannot open", e))?;
        let len = file
            .metadata()
            .map_err(|e| err(path, "cannot stat", e))?
            .len();
        let mut rec = Recovered::default();
        // Shorter than a header: a crash while the journal was being created; nothing was accepted yet.
        if len < FILE_HEADER as u64 {
            file.set_len(0)
                .map_err(|e| err(path, "cannot truncate", e))?;
            rec.truncated_bytes = len;
            let mut h = [0u8; FILE_HEADER];
            h[..8].copy_from_slice(FILE_MAGIC);
            h[8..12].copy_from_slice(&(RECORD as u32).to_ne_bytes());
            h[16..24].copy_from_slice(&fleet_hash.to_ne_bytes());
            file.write_all(&h)
                .map_err(|e| err(path, "cannot write header", e))?;
            file.sync_all().map_err(|e| err(path, "cannot sync", e))?;
        } else {
            let mut r = BufReader::with_capacity(1 << 20, &mut file);
            let mut h = [0u8; FILE_HEADER];
            r.read_exact(&mut h)
                .map_err(|e| err(path, "no header", e))?;
            if &h[..8] != FILE_MAGIC
                || u32::from_ne_bytes(h[8..12].try_into().expect("4 bytes")) as usize != RECORD
            {
                return Err(super::LiveError::State(format!(
                    "{} is not a haulmon journal of this version",
                    path.display()
                )));
            }
            if u64::from_ne_bytes(h[16..24].try_into().expect("8 bytes")) != fleet_hash {
                return Err(super::LiveError::State(format!(
                    "{} was written for another fleet table (the [fleet] or [truck_models] changed); \
                     move it and the daemon's alerts aside to start a new journal",
                    path.display()
                )));
            }
            let mut good_end = FILE_HEADER as u64;
            let mut samples: Vec<StrutSample> = Vec::new();
            let mut bytes = Vec::new();
            loop {
                let mut bh = [0u8; BLOCK_HEADER];
                if read_full(&mut r, &mut bh) != BLOCK_HEADER {
                    break;
                }
                let word = |i: usize| u32::from_ne_bytes(bh[i..i + 4].try_into().expect("4"));
                let long = |i: usize| u64::from_ne_bytes(bh[i..i + 8].try_into().expect("8"));
                if word(0) != BLOCK_MAGIC {
                    break;
                }
                let n = word(4) as usize;
                let crc = word(8);
                bytes.resize(n * RECORD, 0);
                if read_full(&mut r, &mut bytes) != bytes.len() {
                    break;
                }
                let mut hasher = crc32fast::Hasher::new();
                hasher.update(&bh[12..]);
                hasher.update(&bytes);
                if hasher.finalize() != crc {
                    break;
                }
                samples.clear();
                samples.extend(bytes.chunks_exact(RECORD).map(|c| {
                    // SAFETY: any 72 bytes are a valid StrutSample (numbers and u8 codes only).
                    unsafe { std::ptr::read_unaligned(c.as_ptr().cast::<StrutSample>()) }
                }));
                let meta = BlockMeta {
                    received: word(12),
                    publisher: u128::from_ne_bytes(bh[16..32].try_into().expect("16")),
                    seq: long(32),
                    samples_before: long(40),
                };
                each(meta, &samples);
                rec.blocks += 1;
                rec.samples += n as u64;
                good_end += (BLOCK_HEADER + n * RECORD) as u64;
            }
            drop(r);
            if good_end < len {
                rec.truncated_bytes = len - good_end;
                tracing::warn!(
                    journal = %path.display(),
                    bytes = rec.truncated_bytes,
                    "the journal ends in an interrupted write; cutting it off"
                );
                file.set_len(good_end)
                    .map_err(|e| err(path, "cannot truncate", e))?;
            }
        }
        file.seek(SeekFrom::End(0))
            .map_err(|e| err(path, "cannot seek", e))?;
        Ok((
            Journal {
                file,
                path: path.to_path_buf(),
                blocks: rec.blocks,
                samples: rec.samples,
                scratch: Vec::new(),
            },
            rec,
        ))
    }

    /// Append one accepted batch in a single write, so a crash leaves either the whole block or a tail
    /// that fails its CRC.
    pub fn append(
        &mut self,
        publisher: u128,
        header: &BatchHeader,
        received: usize,
        samples: &[StrutSample],
    ) -> Result<(), super::LiveError> {
        let body = samples_as_bytes(samples);
        let b = &mut self.scratch;
        b.clear();
        b.extend_from_slice(&BLOCK_MAGIC.to_ne_bytes());
        b.extend_from_slice(&(samples.len() as u32).to_ne_bytes());
        b.extend_from_slice(&[0; 4]); // CRC, filled below
        b.extend_from_slice(&(received as u32).to_ne_bytes());
        b.extend_from_slice(&publisher.to_ne_bytes());
        b.extend_from_slice(&header.seq.to_ne_bytes());
        b.extend_from_slice(&header.samples_before.to_ne_bytes());
        b.extend_from_slice(body);
        let crc = crc32fast::hash(&b[12..]);
        b[8..12].copy_from_slice(&crc.to_ne_bytes());
        self.file
            .write_all(b)
            .map_err(|e| err(&self.path, "cannot append", e))?;
        self.blocks += 1;
        self.samples += samples.len() as u64;
        Ok(())
    }

    /// Force what was appended to disk (power loss; a killed process loses nothing that was written).
    pub fn sync(&mut self) -> Result<(), super::LiveError> {
        self.file
            .sync_data()
            .map_err(|e| err(&self.path, "cannot sync", e))
    }
}

/// Read until `buf` is full or the file ends; returns the bytes read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> usize {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(_) => break,
        }
    }
    got
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: i64, truck: u32) -> StrutSample {
        StrutSample {
            time_ms: t,
            service_hours_h: 1.5,
            pos_a: f64::NAN,
            pos_b: f64::NAN,
            pos_c: f64::NAN,
            strut_kpa: [1.0, 2.0, 3.0, 4.0],
            speed_mps: 5.0,
            payload_t: 100.0,
            truck,
            gear: 2,
            load_state: 1,
            position_kind: 0,
            _reserved: 0,
        }
    }

    fn read_back(path: &Path, hash: u64) -> (Vec<(BlockMeta, Vec<StrutSample>)>, Recovered) {
        let mut got = Vec::new();
        let (_, rec) = Journal::open(path, hash, |m, s| got.push((m, s.to_vec()))).unwrap();
        (got, rec)
    }

    #[test]
    fn blocks_come_back_and_a_torn_tail_is_cut_off() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.bin");
        let (mut j, rec) = Journal::open(&path, 7, |_, _| panic!("empty")).unwrap();
        assert_eq!(rec.blocks, 0);
        let a: Vec<_> = (0..3).map(|i| sample(i, 0)).collect();
        let b: Vec<_> = (3..8).map(|i| sample(i, 1)).collect();
        let h = |seq, before| BatchHeader {
            seq,
            samples_before: before,
            sent_unix_ns: 0,
        };
        j.append(11, &h(0, 0), 3, &a).unwrap();
        j.append(11, &h(1, 3), 6, &b).unwrap();
        drop(j);
        let (got, rec) = read_back(&path, 7);
        assert_eq!((rec.blocks, rec.samples, rec.truncated_bytes), (2, 8, 0));
        assert_eq!(
            got[1].0,
            BlockMeta {
                publisher: 11,
                received: 6,
                seq: 1,
                samples_before: 3
            }
        );
        assert_eq!(got[1].1.len(), 5);
        assert_eq!(got[1].1[4].time_ms, 7);
        assert!(got[1].1[4].pos_a.is_nan());

        // A crash in the middle of the next append: half a block at the end.
        let len = std::fs::metadata(&path).unwrap().len();
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        let mut torn = Vec::new();
        torn.extend_from_slice(&BLOCK_MAGIC.to_ne_bytes());
        torn.extend_from_slice(&4u32.to_ne_bytes());
        torn.extend_from_slice(&[0xAB; 60]);
        f.write_all(&torn).unwrap();
        drop(f);
        let (got, rec) = read_back(&path, 7);
        assert_eq!(got.len(), 2);
        assert_eq!(rec.truncated_bytes, torn.len() as u64);
        assert_eq!(std::fs::metadata(&path).unwrap().len(), len);

        // A flipped bit inside the last block fails its CRC: that block is cut, the first stays.
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 10;
        bytes[last] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        let (got, rec) = read_back(&path, 7);
        assert_eq!((got.len(), rec.samples), (1, 3));
    }

    #[test]
    fn a_journal_cut_inside_its_header_starts_afresh() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.bin");
        std::fs::write(&path, &FILE_MAGIC[..5]).unwrap();
        let (mut j, rec) = Journal::open(&path, 3, |_, _| panic!("no blocks")).unwrap();
        assert_eq!((rec.blocks, rec.truncated_bytes), (0, 5));
        j.append(1, &BatchHeader::default(), 1, &[sample(1, 0)])
            .unwrap();
        drop(j);
        let (got, _) = read_back(&path, 3);
        assert_eq!(got.len(), 1);
    }

    #[test]
    fn another_fleet_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.bin");
        drop(Journal::open(&path, 1, |_, _| {}).unwrap());
        let e = Journal::open(&path, 2, |_, _| {}).err().unwrap();
        assert!(e.to_string().contains("another fleet"), "{e}");
    }
}
