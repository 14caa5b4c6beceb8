//! The accepted-sample journal: the daemon's source of truth across crashes.
//!
//! Every batch the daemon accepts is appended here *before* it is analysed. The analyzers are deterministic
//! functions of the sample sequence, so after a crash (kill -9 included) the daemon replays the journal
//! (the files after its newest snapshot, [`super::snapshot`]) and gets back exactly the state it had:
//! alerts that were derived but not yet written are written then, and alerts already in alerts.jsonl are
//! recognised by their stable id and not written twice.
//!
//! Layout (host byte order; a local file, not a transfer format):
//! - file header, 32 bytes: magic `HMJRNL\0\x01`, record size (u32, 72), reserved (u32), fleet hash (u64),
//!   reserved (u64). The fleet hash ties the file to the fleet table the `truck` indices refer to.
//! - blocks: magic `0x4A4D4842` (u32), sample count n (u32), CRC-32 (u32) of everything after it in the
//!   block, samples the batch had as received, rejected ones included (u32), publisher id (u128), [`BatchHeader::seq`] (u64), [`BatchHeader::samples_before`]
//!   (u64), then n × 72-byte [`StrutSample`] records.
//!
//! A bad block (cut short, a wrong magic, an impossible count, a failed CRC) with no good block after it
//! can only be the tail of a write that a crash interrupted: it is truncated away (those samples were never
//! acknowledged as accepted). A bad block with good blocks after it is damage in the middle: the reader
//! reports it ([`Fault`]) and resynchronises on the next block that checks out, so one bad byte costs one
//! block, not the rest of the file. A block's sample count is checked against what the file still holds
//! and [`MAX_BLOCK_SAMPLES`] before anything is allocated. A read error is an error, never the end of the
//! file. A file that is not a journal at all is moved aside (`journal.bin.unreadable-<ms>`), not
//! overwritten.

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
/// The largest block a reader believes: far above any batch the daemon takes (`live.max_batch_samples` is
/// validated against it), far below what a corrupt count could ask for.
pub const MAX_BLOCK_SAMPLES: usize = 1 << 20;

/// Damage found while opening the journal (each is logged, counted and recorded in journal_faults.jsonl).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Fault {
    /// Bytes between two good blocks that are no block: skipped.
    BadBlock { offset: u64, bytes: u64 },
    /// The file was not a journal (or not one of this version): moved aside, and a new one started.
    Unreadable { moved_to: String, bytes: u64 },
    /// A snapshot that did not check out or did not load: an older one, or the journal, is used.
    SnapshotUnusable { why: String },
    /// Journal generations after the snapshot are missing: their samples are not in the analysis.
    Discontinuity { missing_generations: String },
}

impl Fault {
    /// The same damage found at every start has the same id (journal_faults.jsonl records it once).
    pub fn id(&self, file: &Path) -> String {
        match self {
            Fault::BadBlock { offset, .. } => format!("bad_block@{offset}@{}", file.display()),
            Fault::Unreadable { moved_to, .. } => format!("unreadable@{moved_to}"),
            Fault::SnapshotUnusable { .. } => format!("snapshot_unusable@{}", file.display()),
            Fault::Discontinuity {
                missing_generations,
            } => format!("discontinuity@{missing_generations}"),
        }
    }
}

/// Where a journaled batch came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlockMeta {
    pub publisher: u128,
    /// Samples in the batch as received (the block holds the accepted ones).
    pub received: u32,
    pub seq: u64,
    pub samples_before: u64,
    /// The publisher's stream ended with this batch ([`super::END_OF_STREAM`]).
    pub end_of_stream: bool,
}

/// In the block's received count (at most [`MAX_BLOCK_SAMPLES`], so the top bit is free): the
/// publisher's stream ended with this batch.
const END_BIT: u32 = 1 << 31;

/// What opening found.
#[derive(Debug, Default, Clone)]
pub struct Recovered {
    pub blocks: u64,
    pub samples: u64,
    /// Bytes of an interrupted last write that were cut off.
    pub truncated_bytes: u64,
    pub faults: Vec<Fault>,
}

impl Recovered {
    /// Add what another journal file held; its faults go to `faults` with the file they are in.
    pub fn add(&mut self, other: Recovered, file: &Path, faults: &mut Vec<(PathBuf, Fault)>) {
        self.blocks += other.blocks;
        self.samples += other.samples;
        self.truncated_bytes += other.truncated_bytes;
        faults.extend(other.faults.into_iter().map(|f| (file.to_path_buf(), f)));
    }
}

pub struct Journal {
    file: File,
    /// Bytes through the last whole block: where the next block goes, and where a failed append is cut
    /// back to.
    len: u64,
    path: PathBuf,
    pub blocks: u64,
    pub samples: u64,
    scratch: Vec<u8>,
    /// Appended since the last sync: a receipt must wait for one.
    unsynced: bool,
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

/// What is at an offset of the journal.
enum Block {
    /// A block that checks out; the next one starts at `next`.
    Good { meta: BlockMeta, next: u64 },
    /// No block: cut short, a wrong magic, an impossible count or a failed CRC.
    Bad,
    /// The end of the file, exactly.
    End,
}

/// Reads blocks at given offsets, seeking only when the offset is not where the last read ended.
struct BlockReader<R> {
    r: BufReader<R>,
    at: u64,
    len: u64,
    /// The samples of the last good block.
    samples: Vec<StrutSample>,
    bytes: Vec<u8>,
}

impl<R: Read + Seek> BlockReader<R> {
    fn read_exact(&mut self, pos: u64, buf: &mut [u8]) -> std::io::Result<()> {
        if self.at != pos {
            self.r.seek(SeekFrom::Start(pos))?;
        }
        self.r.read_exact(buf)?;
        self.at = pos + buf.len() as u64;
        Ok(())
    }

    fn block(&mut self, pos: u64) -> std::io::Result<Block> {
        if pos == self.len {
            return Ok(Block::End);
        }
        if self.len - pos < BLOCK_HEADER as u64 {
            return Ok(Block::Bad);
        }
        let mut bh = [0u8; BLOCK_HEADER];
        self.read_exact(pos, &mut bh)?;
        let word = |i: usize| u32::from_ne_bytes(bh[i..i + 4].try_into().expect("4"));
        let long = |i: usize| u64::from_ne_bytes(bh[i..i + 8].try_into().expect("8"));
        let n = word(4) as usize;
        // Bounded before anything is allocated: by the file and by the largest believable block.
        let body = (n * RECORD) as u64;
        if word(0) != BLOCK_MAGIC
            || n > MAX_BLOCK_SAMPLES
            || body > self.len - pos - BLOCK_HEADER as u64
        {
            return Ok(Block::Bad);
        }
        let mut bytes = std::mem::take(&mut self.bytes);
        bytes.resize(n * RECORD, 0);
        let read = self.read_exact(pos + BLOCK_HEADER as u64, &mut bytes);
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(&bh[12..]);
        hasher.update(&bytes);
        let good = hasher.finalize() == word(8);
        if good {
            self.samples.clear();
            self.samples.extend(bytes.chunks_exact(RECORD).map(|c| {
                // SAFETY: any 72 bytes are a valid StrutSample (numbers and u8 codes only).
                unsafe { std::ptr::read_unaligned(c.as_ptr().cast::<StrutSample>()) }
            }));
        }
        self.bytes = bytes;
        read?;
        if !good {
            return Ok(Block::Bad);
        }
        Ok(Block::Good {
            meta: BlockMeta {
                received: word(12) & !END_BIT,
                end_of_stream: word(12) & END_BIT != 0,
                publisher: u128::from_ne_bytes(bh[16..32].try_into().expect("16")),
                seq: long(32),
                samples_before: long(40),
            },
            next: pos + BLOCK_HEADER as u64 + body,
        })
    }

    /// The offset of the first good block after `from`, if any: candidates are where the block magic
    /// appears.
    fn next_good(&mut self, from: u64) -> std::io::Result<Option<u64>> {
        let magic = BLOCK_MAGIC.to_ne_bytes();
        let mut chunk = vec![0u8; 1 << 16];
        let mut base = from;
        while base + (BLOCK_HEADER as u64) <= self.len {
            let want = ((self.len - base) as usize).min(chunk.len());
            self.read_exact(base, &mut chunk[..want])?;
            let candidates: Vec<u64> = chunk[..want]
                .windows(4)
                .enumerate()
                .filter(|(_, w)| *w == magic)
                .map(|(i, _)| base + i as u64)
                .collect();
            for c in candidates {
                if matches!(self.block(c)?, Block::Good { .. }) {
                    return Ok(Some(c));
                }
            }
            // Overlap by 3 so that a magic split across two chunks is still seen.
            base += (want as u64).saturating_sub(3).max(1);
        }
        Ok(None)
    }
}

/// Hand every good block of a journal of `len` bytes (its header checked) to `each` in order, skipping
/// damage in the middle (recorded in `rec`); returns where the good blocks end. A read error is an
/// error, never taken for the end of the file: the caller then truncates nothing.
fn read_blocks<R: Read + Seek>(
    file: R,
    path: &Path,
    len: u64,
    each: &mut impl FnMut(BlockMeta, &[StrutSample]),
    rec: &mut Recovered,
) -> Result<u64, super::LiveError> {
    let mut r = BlockReader {
        r: BufReader::with_capacity(1 << 20, file),
        at: 0,
        len,
        samples: Vec::new(),
        bytes: Vec::new(),
    };
    r.r.seek(SeekFrom::Start(FILE_HEADER as u64))
        .map_err(|e| err(path, "cannot seek", e))?;
    r.at = FILE_HEADER as u64;
    let io = |e| err(path, "cannot read", e);
    let mut pos = FILE_HEADER as u64;
    loop {
        match r.block(pos).map_err(io)? {
            Block::End => break,
            Block::Good { meta, next } => {
                each(meta, &r.samples);
                rec.blocks += 1;
                rec.samples += r.samples.len() as u64;
                pos = next;
            }
            Block::Bad => match r.next_good(pos + 1).map_err(io)? {
                Some(good) => {
                    tracing::error!(
                        journal = %path.display(),
                        offset = pos,
                        bytes = good - pos,
                        "damaged journal block skipped; reading on from the next good one"
                    );
                    rec.faults.push(Fault::BadBlock {
                        offset: pos,
                        bytes: good - pos,
                    });
                    pos = good;
                }
                None => break,
            },
        }
    }
    Ok(pos)
}

fn write_header(file: &mut File, path: &Path, fleet_hash: u64) -> Result<(), super::LiveError> {
    let mut h = [0u8; FILE_HEADER];
    h[..8].copy_from_slice(FILE_MAGIC);
    h[8..12].copy_from_slice(&(RECORD as u32).to_ne_bytes());
    h[16..24].copy_from_slice(&fleet_hash.to_ne_bytes());
    file.write_all(&h)
        .map_err(|e| err(path, "cannot write header", e))?;
    file.sync_all().map_err(|e| err(path, "cannot sync", e))
}

fn open_rw(path: &Path) -> Result<File, super::LiveError> {
    OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| err(path, "cannot open", e))
}

impl Journal {
    /// Open (or create) the journal, handing every good block to `each` in order, skipping (and
    /// reporting) damage in the middle, and truncating an interrupted tail.
    pub fn open(
        path: &Path,
        fleet_hash: u64,
        mut each: impl FnMut(BlockMeta, &[StrutSample]),
    ) -> Result<(Journal, Recovered), super::LiveError> {
        let mut file = open_rw(path)?;
        let mut len = file
            .metadata()
            .map_err(|e| err(path, "cannot stat", e))?
            .len();
        let mut rec = Recovered::default();
        let mut h = [0u8; FILE_HEADER];
        let head = (len as usize).min(FILE_HEADER);
        file.read_exact(&mut h[..head])
            .map_err(|e| err(path, "cannot read the header", e))?;
        // A header cut short where it matches ours: a crash while the journal was being created, before
        // anything was accepted. Anything else that is not our header is not ours to overwrite.
        let created_torn =
            len < FILE_HEADER as u64 && h[..head.min(8)] == FILE_MAGIC[..head.min(8)];
        let ours = len >= FILE_HEADER as u64
            && &h[..8] == FILE_MAGIC
            && u32::from_ne_bytes(h[8..12].try_into().expect("4 bytes")) as usize == RECORD;
        if !created_torn && !ours {
            let moved = path.with_extension(format!(
                "bin.unreadable-{}",
                jiff::Timestamp::now().as_millisecond()
            ));
            drop(file);
            std::fs::rename(path, &moved).map_err(|e| err(path, "cannot move aside", e))?;
            haulmon_engine::durable::sync_dir(path)
                .map_err(|e| err(path, "cannot sync its folder", e))?;
            tracing::error!(
                journal = %path.display(),
                moved_to = %moved.display(),
                bytes = len,
                "the journal is not a haulmon journal of this version; moved aside, starting a new one"
            );
            rec.faults.push(Fault::Unreadable {
                moved_to: moved.display().to_string(),
                bytes: len,
            });
            file = open_rw(path)?;
            len = 0;
        }
        if len < FILE_HEADER as u64 {
            if len > 0 {
                tracing::warn!(journal = %path.display(), bytes = len, "the journal's header was cut short while it was created; starting it again");
            }
            file.set_len(0)
                .map_err(|e| err(path, "cannot truncate", e))?;
            file.seek(SeekFrom::Start(0))
                .map_err(|e| err(path, "cannot seek", e))?;
            rec.truncated_bytes = len;
            write_header(&mut file, path, fleet_hash)?;
            // A new journal's folder entry, too.
            haulmon_engine::durable::sync_dir(path)
                .map_err(|e| err(path, "cannot sync its folder", e))?;
        } else {
            if u64::from_ne_bytes(h[16..24].try_into().expect("8 bytes")) != fleet_hash {
                return Err(super::LiveError::State(format!(
                    "{} was written for another fleet table (the [fleet] or [truck_models] changed); \
                     move it and the daemon's alerts aside to start a new journal",
                    path.display()
                )));
            }
            let pos = read_blocks(&mut file, path, len, &mut each, &mut rec)?;
            if pos < len {
                rec.truncated_bytes = len - pos;
                tracing::warn!(
                    journal = %path.display(),
                    bytes = rec.truncated_bytes,
                    "the journal ends in an interrupted write; cutting it off"
                );
                file.set_len(pos)
                    .map_err(|e| err(path, "cannot truncate", e))?;
            }
        }
        let len = file
            .seek(SeekFrom::End(0))
            .map_err(|e| err(path, "cannot seek", e))?;
        Ok((
            Journal {
                file,
                len,
                path: path.to_path_buf(),
                blocks: rec.blocks,
                samples: rec.samples,
                scratch: Vec::new(),
                // What the last process wrote may still be in the page cache only (it was killed before its
                // sync): sync before the first receipt.
                unsynced: true,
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
        let end = if header.flags & super::END_OF_STREAM != 0 {
            END_BIT
        } else {
            0
        };
        b.extend_from_slice(&(received as u32 | end).to_ne_bytes());
        b.extend_from_slice(&publisher.to_ne_bytes());
        b.extend_from_slice(&header.seq.to_ne_bytes());
        b.extend_from_slice(&header.samples_before.to_ne_bytes());
        b.extend_from_slice(body);
        let crc = crc32fast::hash(&b[12..]);
        b[8..12].copy_from_slice(&crc.to_ne_bytes());
        if let Err(e) = self.file.write_all(b) {
            // A full disk can take part of the block: cut it off, so the next block follows the last
            // whole one instead of damage the reader would have to skip.
            if let Err(cut) = self
                .file
                .set_len(self.len)
                .and_then(|()| self.file.seek(SeekFrom::Start(self.len)).map(|_| ()))
            {
                tracing::error!(journal = %self.path.display(), "cannot cut a failed append back: {cut}");
            }
            return Err(err(&self.path, "cannot append", e));
        }
        self.len += b.len() as u64;
        self.blocks += 1;
        self.samples += samples.len() as u64;
        self.unsynced = true;
        Ok(())
    }

    /// Samples appended to this file (a journal file begun after a snapshot holds only what came since).
    pub fn len_samples(&self) -> u64 {
        self.samples
    }

    /// Move this file to `archive` and go on in a new, empty one at the same path (after a snapshot,
    /// which covers everything in this one). What was appended is synced first. The new file is made
    /// beside it before anything is renamed, so a full disk fails the rotation, not the journal: on an
    /// error before the renames (or if only the second failed, renamed back) this journal is as it was;
    /// after them, `archive` exists and this journal is the new file.
    pub fn rotate(&mut self, archive: &Path, fleet_hash: u64) -> Result<(), super::LiveError> {
        self.sync()?;
        let mut next_path = self.path.as_os_str().to_owned();
        next_path.push(".next");
        let next_path = PathBuf::from(next_path);
        let _ = std::fs::remove_file(&next_path);
        let (next, _) = Journal::open(&next_path, fleet_hash, |_, _| {})?;
        std::fs::rename(&self.path, archive).map_err(|e| err(&self.path, "cannot archive", e))?;
        if let Err(e) = std::fs::rename(&next_path, &self.path) {
            let _ = std::fs::rename(archive, &self.path);
            return Err(err(&self.path, "cannot start the next journal file", e));
        }
        // Renamed: from here on this journal is the new file, whatever the folder's sync says (an
        // error still fails the rotation, so that no snapshot relies on renames not yet on disk).
        *self = Journal {
            path: self.path.clone(),
            ..next
        };
        haulmon_engine::durable::sync_dir(&self.path)
            .map_err(|e| err(&self.path, "cannot sync its folder", e))
    }

    /// Force what was appended to disk (power loss; a killed process loses nothing that was written).
    /// Nothing to do when nothing was appended since the last sync.
    pub fn sync(&mut self) -> Result<(), super::LiveError> {
        if !self.unsynced {
            return Ok(());
        }
        self.file
            .sync_data()
            .map_err(|e| err(&self.path, "cannot sync", e))?;
        self.unsynced = false;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::END_OF_STREAM;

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
        let h = |seq, before, flags| BatchHeader {
            seq,
            samples_before: before,
            flags,
            ..Default::default()
        };
        j.append(11, &h(0, 0, 0), 3, &a).unwrap();
        j.append(11, &h(1, 3, END_OF_STREAM), 6, &b).unwrap();
        drop(j);
        let (got, rec) = read_back(&path, 7);
        assert_eq!((rec.blocks, rec.samples, rec.truncated_bytes), (2, 8, 0));
        assert_eq!(
            got[1].0,
            BlockMeta {
                publisher: 11,
                received: 6,
                seq: 1,
                samples_before: 3,
                end_of_stream: true,
            }
        );
        assert!(!got[0].0.end_of_stream);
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

    /// A file with a bad sector at `fail_at`, as the kernel reads one: a read gives the bytes before it
    /// (a short read), and the next read fails with EIO.
    struct BadSector {
        bytes: std::io::Cursor<Vec<u8>>,
        fail_at: u64,
    }

    impl Read for BadSector {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let at = self.bytes.position();
            if at >= self.fail_at {
                return Err(std::io::Error::from_raw_os_error(5));
            }
            let n = buf.len().min((self.fail_at - at) as usize);
            self.bytes.read(&mut buf[..n])
        }
    }

    impl Seek for BadSector {
        fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
            self.bytes.seek(to)
        }
    }

    /// A read error is an error, not the end of the journal: the blocks before it are handed on, and
    /// nothing is returned as the good end to truncate at. At 8111aae a read error ended the read like
    /// the end of the file, and the daemon cut the journal there.
    #[test]
    fn a_read_error_is_an_error_not_the_end_of_the_journal() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.bin");
        let (mut j, _) = Journal::open(&path, 7, |_, _| panic!("empty")).unwrap();
        let mut block_ends = Vec::new();
        for b in 0..3 {
            let samples: Vec<_> = (0..100).map(|i| sample(b * 100 + i, 0)).collect();
            let header = BatchHeader {
                seq: b as u64,
                ..Default::default()
            };
            j.append(1, &header, samples.len(), &samples).unwrap();
            j.sync().unwrap();
            block_ends.push(std::fs::metadata(&path).unwrap().len());
        }
        let bytes = std::fs::read(&path).unwrap();
        let len = bytes.len() as u64;
        // The bad sector is in the middle of the second block.
        let fail_at = (block_ends[0] + block_ends[1]) / 2;
        let file = BadSector {
            bytes: std::io::Cursor::new(bytes.clone()),
            fail_at,
        };
        let mut got = Vec::new();
        let mut rec = Recovered::default();
        let result = read_blocks(file, &path, len, &mut |m, _| got.push(m.seq), &mut rec);
        let e = result.expect_err("a read error must not end the read quietly");
        assert!(e.to_string().contains("cannot read"), "{e}");
        assert!(e.to_string().contains("journal.bin"), "{e}");
        assert_eq!(got, [0]);
        // The same bytes without the bad sector read to the end.
        let whole = std::io::Cursor::new(bytes);
        let mut rec = Recovered::default();
        let end = read_blocks(whole, &path, len, &mut |_, _| {}, &mut rec).unwrap();
        assert_eq!((end, rec.blocks), (len, 3));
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

    /// Something done to a journal's bytes from an offset on.
    type Damage = dyn Fn(&mut [u8]);

    /// Three blocks of `per` samples each (publisher 5, seq 0..3) in a fresh journal; returns the byte
    /// offset where each block starts.
    fn three_blocks(path: &Path, per: usize) -> Vec<u64> {
        let (mut j, _) = Journal::open(path, 9, |_, _| {}).unwrap();
        let mut starts = Vec::new();
        for seq in 0..3u64 {
            starts.push(std::fs::metadata(path).unwrap().len());
            let s: Vec<_> = (0..per)
                .map(|i| sample((seq as usize * per + i) as i64, 0))
                .collect();
            let h = BatchHeader {
                seq,
                samples_before: seq * per as u64,
                ..Default::default()
            };
            j.append(5, &h, per, &s).unwrap();
        }
        starts
    }

    /// One flipped byte in the middle block, or a count of 0xFFFFFFF0 there, costs that block only: the
    /// blocks after it come back, the damage is reported, nothing is truncated and nothing huge is
    /// allocated. At 8111aae the first truncated everything after it and the second aborted every start
    /// ("memory allocation of 309237644160 bytes failed").
    #[test]
    fn damage_in_the_middle_costs_one_block_and_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        // (what, offset in the block, the damage done there)
        let flip = |b: &mut [u8]| b[0] ^= 0x5A;
        let huge = |b: &mut [u8]| b[..4].copy_from_slice(&0xFFFF_FFF0u32.to_ne_bytes());
        let cases: [(&str, usize, &Damage); 2] = [
            ("flipped byte", 48 + 72 * 3, &flip),
            ("huge count", 4, &huge),
        ];
        for (what, at, damage) in cases {
            let path = dir.path().join(format!("{}.bin", what.replace(' ', "_")));
            let starts = three_blocks(&path, 10);
            let mut raw = std::fs::read(&path).unwrap();
            let len = raw.len();
            damage(&mut raw[starts[1] as usize + at..]);
            std::fs::write(&path, &raw).unwrap();
            let (got, rec) = read_back(&path, 9);
            let seqs: Vec<u64> = got.iter().map(|(m, _)| m.seq).collect();
            assert_eq!(seqs, [0, 2], "{what}");
            assert_eq!(rec.truncated_bytes, 0, "{what}");
            assert_eq!(
                rec.faults,
                [Fault::BadBlock {
                    offset: starts[1],
                    bytes: starts[2] - starts[1]
                }],
                "{what}"
            );
            assert_eq!(
                std::fs::metadata(&path).unwrap().len() as usize,
                len,
                "{what}"
            );
        }
    }

    /// A huge count in the last block is an interrupted tail: cut, without allocating it.
    #[test]
    fn a_huge_count_at_the_end_is_cut_without_allocating_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.bin");
        let starts = three_blocks(&path, 4);
        let mut raw = std::fs::read(&path).unwrap();
        let o = starts[2] as usize + 4;
        raw[o..o + 4].copy_from_slice(&0xFFFF_FFF0u32.to_ne_bytes());
        std::fs::write(&path, &raw).unwrap();
        let (got, rec) = read_back(&path, 9);
        assert_eq!((got.len(), rec.faults.len()), (2, 0));
        assert_eq!(std::fs::metadata(&path).unwrap().len(), starts[2]);
    }

    /// A file that is no journal (20 bytes of something else, or a whole file with another magic) is
    /// moved aside, not overwritten, and reported; a new journal starts. At 8111aae the 20-byte file was
    /// silently overwritten.
    #[test]
    fn a_file_that_is_no_journal_is_moved_aside() {
        let dir = tempfile::tempdir().unwrap();
        for (name, content) in [("short", vec![7u8; 20]), ("foreign", vec![1u8; 4096])] {
            let path = dir.path().join(format!("{name}.bin"));
            std::fs::write(&path, &content).unwrap();
            let (mut j, rec) = Journal::open(&path, 9, |_, _| panic!("no blocks")).unwrap();
            let [Fault::Unreadable { moved_to, bytes }] = &rec.faults[..] else {
                panic!("{name}: {:?}", rec.faults)
            };
            assert_eq!(*bytes, content.len() as u64);
            assert_eq!(
                std::fs::read(moved_to).unwrap(),
                content,
                "{name}: kept as it was"
            );
            j.append(1, &BatchHeader::default(), 1, &[sample(1, 0)])
                .unwrap();
            drop(j);
            assert_eq!(read_back(&path, 9).0.len(), 1, "{name}: a new journal");
        }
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
