//! A log's bytes as the record reader sees them: the file as it is, or gunzipped when it starts with
//! the gzip magic (exports often come as `.csv.gz`). The test is on the content, not the name, so a
//! compressed stream on stdin reads the same, and the first bytes are peeked without a seek, so pipes
//! and FIFOs work as files do.

use std::fs::File;
use std::io::{Chain, Cursor, Read};

use flate2::read::MultiGzDecoder;

const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

type Peeked = Chain<Cursor<Vec<u8>>, File>;

/// Counts the bytes read through it: a compressed log's progress is in file bytes.
pub struct Counted<R> {
    inner: R,
    pub bytes: u64,
}

impl<R: Read> Read for Counted<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }
}

pub enum Source {
    Plain(Peeked),
    /// Multi-member, as `cat a.gz b.gz` and some exporters write; and what damaged its compressed data,
    /// once seen.
    Gzip(Box<MultiGzDecoder<Counted<Peeked>>>, Option<String>),
}

impl Source {
    /// Look at the first bytes of `file` (read, then put back in front) and decompress if they are
    /// gzip's.
    pub fn new(mut file: File) -> std::io::Result<Source> {
        let mut head = Vec::with_capacity(2);
        while head.len() < 2 {
            let mut b = [0u8; 2];
            let n = file.read(&mut b[..2 - head.len()])?;
            if n == 0 {
                break;
            }
            head.extend_from_slice(&b[..n]);
        }
        let gzip = head == GZIP_MAGIC;
        let peeked = Cursor::new(head).chain(file);
        Ok(if gzip {
            Source::Gzip(
                Box::new(MultiGzDecoder::new(Counted {
                    inner: peeked,
                    bytes: 0,
                })),
                None,
            )
        } else {
            Source::Plain(peeked)
        })
    }

    /// File bytes consumed so far for a compressed log; None for a plain one (its reader counts).
    pub fn compressed_bytes(&self) -> Option<u64> {
        match self {
            Source::Plain(_) => None,
            Source::Gzip(d, _) => Some(d.get_ref().bytes),
        }
    }

    /// Why the compressed data ended early, once: the file's end as far as its rows go.
    pub fn take_damage(&mut self) -> Option<String> {
        match self {
            Source::Plain(_) => None,
            Source::Gzip(_, damage) => damage.take(),
        }
    }
}

impl Read for Source {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Source::Plain(r) => r.read(buf),
            // Damaged compressed data — garbage after the last member, a member cut short, a bad
            // checksum — ends the file's text where it stops decoding, instead of failing the run
            // (#37: trailing garbage after a good gzip stopped the whole replay with "unexpected end of
            // file"); the reader reports it as the file's last, rejected, row. An error of the file
            // itself (the disk) stays an error.
            Source::Gzip(_, Some(_)) => Ok(0),
            Source::Gzip(r, damage) => match r.read(buf) {
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::InvalidInput
                            | std::io::ErrorKind::InvalidData
                            | std::io::ErrorKind::UnexpectedEof
                    ) =>
                {
                    *damage = Some(e.to_string());
                    Ok(0)
                }
                other => other,
            },
        }
    }
}
