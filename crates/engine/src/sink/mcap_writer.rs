//! A chunked, zstd-compressed MCAP writer for the recorder (format: the MCAP specification, mcap.dev/spec):
//! schemas and channels as they are added, messages in chunks with message indexes, and at the end the
//! metadata, a summary section (schemas, channels, statistics, chunk and metadata indexes, summary
//! offsets) and the footer, with CRCs of every chunk, of the data section and of the summary.
//!
//! Why not the `mcap` crate's writer: it pushes every message through five nested `Write` layers into a
//! streaming zstd encoder, and on a recording of small messages that is the recorder's whole cost. Here a
//! message is one copy into the open chunk's buffer, and a full chunk is compressed in one call (replay of
//! the synth week, recording on and segments off: docs/OUTPUTS.md). The `mcap` crate stays the reader in
//! the tests, beside the reference Python package.

use std::io::{self, Write};

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// Little-endian record fields appended to a byte buffer.
trait Put {
    fn u16(&mut self, v: u16);
    fn u32(&mut self, v: u32);
    fn u64(&mut self, v: u64);
    fn str(&mut self, s: &str);
    /// A map<string, string>: its byte length, then the pairs.
    fn str_map(&mut self, map: &[(String, String)]);
}

impl Put for Vec<u8> {
    fn u16(&mut self, v: u16) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.extend_from_slice(s.as_bytes());
    }
    fn str_map(&mut self, map: &[(String, String)]) {
        let len: usize = map.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
        self.u32(len as u32);
        for (k, v) in map {
            self.str(k);
            self.str(v);
        }
    }
}

/// A record: opcode, body length, body.
fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut r = Vec::with_capacity(9 + body.len());
    r.push(op);
    r.u64(body.len() as u64);
    r.extend_from_slice(body);
    r
}

struct ChunkIndex {
    start_ns: u64,
    end_ns: u64,
    offset: u64,
    length: u64,
    /// (channel, file offset of its message index record).
    message_index_offsets: Vec<(u16, u64)>,
    message_index_length: u64,
    compressed_size: u64,
    uncompressed_size: u64,
}

pub struct McapWriter<W: Write> {
    out: W,
    /// Bytes written to `out`.
    pos: u64,
    /// CRC of the data section so far (from the magic on).
    data_crc: crc32fast::Hasher,
    /// Schema and channel records, kept for the summary.
    schemas: Vec<Vec<u8>>,
    channels: Vec<Vec<u8>>,
    chunk_size: usize,
    /// The open chunk's records, uncompressed.
    chunk: Vec<u8>,
    /// The open chunk's message time range, ns.
    chunk_times: Option<(u64, u64)>,
    /// Per channel id: (log time, offset in the open chunk) of its messages there.
    chunk_messages: Vec<Vec<(u64, u64)>>,
    compressor: zstd::bulk::Compressor<'static>,
    compressed: Vec<u8>,
    chunk_indexes: Vec<ChunkIndex>,
    /// (offset, length, name) of each metadata record.
    metadata_indexes: Vec<(u64, u64, String)>,
    /// Per channel id: messages written.
    channel_counts: Vec<u64>,
    times: Option<(u64, u64)>,
}

impl<W: Write> McapWriter<W> {
    /// Start a file: magic and header. Chunks close when their records reach `chunk_size` bytes.
    pub fn new(mut out: W, library: &str, zstd_level: i32, chunk_size: usize) -> io::Result<Self> {
        let mut body = Vec::new();
        body.str("");
        body.str(library);
        let header = record(op::HEADER, &body);
        let mut data_crc = crc32fast::Hasher::new();
        for part in [MAGIC, &header[..]] {
            out.write_all(part)?;
            data_crc.update(part);
        }
        Ok(McapWriter {
            out,
            pos: (MAGIC.len() + header.len()) as u64,
            data_crc,
            schemas: Vec::new(),
            channels: Vec::new(),
            chunk_size,
            chunk: Vec::with_capacity(chunk_size + (64 << 10)),
            chunk_times: None,
            chunk_messages: Vec::new(),
            compressor: zstd::bulk::Compressor::new(zstd_level)?,
            compressed: Vec::new(),
            chunk_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
            channel_counts: Vec::new(),
            times: None,
        })
    }

    /// The output, e.g. to start its write-back.
    pub fn get_ref(&self) -> &W {
        &self.out
    }

    /// Bytes handed to the output so far.
    pub fn bytes_written(&self) -> u64 {
        self.pos
    }

    /// Bytes into the data section, outside any chunk.
    fn write_data(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.out.write_all(bytes)?;
        self.data_crc.update(bytes);
        self.pos += bytes.len() as u64;
        Ok(())
    }

    /// Add a schema; returns its id (from 1).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        let id = self.schemas.len() as u16 + 1;
        let mut body = Vec::new();
        body.u16(id);
        body.str(name);
        body.str(encoding);
        body.u32(data.len() as u32);
        body.extend_from_slice(data);
        let r = record(op::SCHEMA, &body);
        self.write_data(&r)?;
        self.schemas.push(r);
        Ok(id)
    }

    /// Add a channel; returns its id (from 0). Its record precedes, in the file, every chunk holding its
    /// messages (the open chunk is written when it closes).
    pub fn add_channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        message_encoding: &str,
        metadata: &[(String, String)],
    ) -> io::Result<u16> {
        let id = self.channels.len() as u16;
        let mut body = Vec::new();
        body.u16(id);
        body.u16(schema_id);
        body.str(topic);
        body.str(message_encoding);
        body.str_map(metadata);
        let r = record(op::CHANNEL, &body);
        self.write_data(&r)?;
        self.channels.push(r);
        self.chunk_messages.push(Vec::new());
        self.channel_counts.push(0);
        Ok(id)
    }

    /// Append a message to the open chunk, closing the chunk when it is full.
    pub fn write(
        &mut self,
        channel: u16,
        sequence: u32,
        time_ns: u64,
        data: &[u8],
    ) -> io::Result<()> {
        let c = channel as usize;
        self.chunk_messages[c].push((time_ns, self.chunk.len() as u64));
        self.chunk_times = Some(match self.chunk_times {
            Some((a, b)) => (a.min(time_ns), b.max(time_ns)),
            None => (time_ns, time_ns),
        });
        self.channel_counts[c] += 1;
        let ch = &mut self.chunk;
        ch.push(op::MESSAGE);
        ch.u64(22 + data.len() as u64);
        ch.u16(channel);
        ch.u32(sequence);
        ch.u64(time_ns);
        ch.u64(time_ns);
        ch.extend_from_slice(data);
        if self.chunk.len() >= self.chunk_size {
            self.close_chunk()?;
        }
        Ok(())
    }

    /// Compress and write the open chunk and its message indexes.
    fn close_chunk(&mut self) -> io::Result<()> {
        let Some((start_ns, end_ns)) = self.chunk_times.take() else {
            return Ok(());
        };
        let uncompressed_crc = crc32fast::hash(&self.chunk);
        self.compressed.clear();
        self.compressed
            .reserve(zstd::compress_bound(self.chunk.len()));
        self.compressor
            .compress_to_buffer(&self.chunk, &mut self.compressed)?;
        let mut head = Vec::with_capacity(64);
        head.push(op::CHUNK);
        let body_len = 8 + 8 + 8 + 4 + 4 + 4 + 8 + self.compressed.len();
        head.u64(body_len as u64);
        head.u64(start_ns);
        head.u64(end_ns);
        head.u64(self.chunk.len() as u64);
        head.u32(uncompressed_crc);
        head.str("zstd");
        head.u64(self.compressed.len() as u64);
        let offset = self.pos;
        self.write_data(&head)?;
        let compressed = std::mem::take(&mut self.compressed);
        let written = self.write_data(&compressed);
        self.compressed = compressed;
        written?;
        let length = self.pos - offset;
        let mut indexes = Vec::new();
        let mut offsets = Vec::new();
        for (channel, entries) in self.chunk_messages.iter_mut().enumerate() {
            if entries.is_empty() {
                continue;
            }
            offsets.push((channel as u16, self.pos + indexes.len() as u64));
            let mut body = Vec::with_capacity(6 + 16 * entries.len());
            body.u16(channel as u16);
            body.u32(16 * entries.len() as u32);
            for (t, o) in entries.drain(..) {
                body.u64(t);
                body.u64(o);
            }
            indexes.extend_from_slice(&record(op::MESSAGE_INDEX, &body));
        }
        self.write_data(&indexes)?;
        self.chunk_indexes.push(ChunkIndex {
            start_ns,
            end_ns,
            offset,
            length,
            message_index_offsets: offsets,
            message_index_length: indexes.len() as u64,
            compressed_size: self.compressed.len() as u64,
            uncompressed_size: self.chunk.len() as u64,
        });
        self.times = Some(match self.times {
            Some((a, b)) => (a.min(start_ns), b.max(end_ns)),
            None => (start_ns, end_ns),
        });
        self.chunk.clear();
        Ok(())
    }

    /// A metadata record (after the open chunk is written), indexed in the summary.
    pub fn write_metadata(&mut self, name: &str, metadata: &[(String, String)]) -> io::Result<()> {
        self.close_chunk()?;
        let mut body = Vec::new();
        body.str(name);
        body.str_map(metadata);
        let r = record(op::METADATA, &body);
        self.metadata_indexes
            .push((self.pos, r.len() as u64, name.to_string()));
        self.write_data(&r)
    }

    /// Close the open chunk, end the data section and write the summary and footer; returns the output.
    pub fn finish(mut self) -> io::Result<W> {
        self.close_chunk()?;
        let mut end = Vec::new();
        end.u32(self.data_crc.clone().finalize());
        let end = record(op::DATA_END, &end);
        self.out.write_all(&end)?;
        self.pos += end.len() as u64;

        let summary_start = self.pos;
        let mut summary = Vec::new();
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        let mut group = |summary: &mut Vec<u8>, op: u8, records: &[Vec<u8>]| {
            if records.is_empty() {
                return;
            }
            let start = summary_start + summary.len() as u64;
            for r in records {
                summary.extend_from_slice(r);
            }
            groups.push((op, start, summary_start + summary.len() as u64 - start));
        };
        group(&mut summary, op::SCHEMA, &self.schemas);
        group(&mut summary, op::CHANNEL, &self.channels);
        let (first, last) = self.times.unwrap_or((0, 0));
        let mut stats = Vec::new();
        stats.u64(self.channel_counts.iter().sum());
        stats.u16(self.schemas.len() as u16);
        stats.u32(self.channels.len() as u32);
        stats.u32(0);
        stats.u32(self.metadata_indexes.len() as u32);
        stats.u32(self.chunk_indexes.len() as u32);
        stats.u64(first);
        stats.u64(last);
        stats.u32(10 * self.channel_counts.len() as u32);
        for (channel, n) in self.channel_counts.iter().enumerate() {
            stats.u16(channel as u16);
            stats.u64(*n);
        }
        group(
            &mut summary,
            op::STATISTICS,
            &[record(op::STATISTICS, &stats)],
        );
        let chunk_indexes: Vec<Vec<u8>> = self
            .chunk_indexes
            .iter()
            .map(|c| {
                let mut b = Vec::new();
                b.u64(c.start_ns);
                b.u64(c.end_ns);
                b.u64(c.offset);
                b.u64(c.length);
                b.u32(10 * c.message_index_offsets.len() as u32);
                for (channel, offset) in &c.message_index_offsets {
                    b.u16(*channel);
                    b.u64(*offset);
                }
                b.u64(c.message_index_length);
                b.str("zstd");
                b.u64(c.compressed_size);
                b.u64(c.uncompressed_size);
                record(op::CHUNK_INDEX, &b)
            })
            .collect();
        group(&mut summary, op::CHUNK_INDEX, &chunk_indexes);
        let metadata_indexes: Vec<Vec<u8>> = self
            .metadata_indexes
            .iter()
            .map(|(offset, length, name)| {
                let mut b = Vec::new();
                b.u64(*offset);
                b.u64(*length);
                b.str(name);
                record(op::METADATA_INDEX, &b)
            })
            .collect();
        group(&mut summary, op::METADATA_INDEX, &metadata_indexes);
        let offsets_start = summary_start + summary.len() as u64;
        for (op, start, length) in groups {
            let mut b = vec![op];
            b.u64(start);
            b.u64(length);
            summary.extend_from_slice(&record(op::SUMMARY_OFFSET, &b));
        }
        // The footer's CRC covers the summary and the footer up to the CRC itself.
        summary.push(op::FOOTER);
        summary.u64(20);
        summary.u64(summary_start);
        summary.u64(offsets_start);
        let crc = crc32fast::hash(&summary);
        summary.u32(crc);
        summary.extend_from_slice(MAGIC);
        self.out.write_all(&summary)?;
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Written here, read back by the `mcap` crate's reader (the oracle): messages in order with their
    /// channels and times, the summary's statistics and indexes, the metadata, CRCs checked.
    #[test]
    fn the_mcap_crate_reads_what_it_writes() {
        let mut w = McapWriter::new(Vec::new(), "test", 1, 300).unwrap();
        let s = w.add_schema("haulmon.Test", "protobuf", b"schema").unwrap();
        let meta = vec![("truck".to_string(), "HT101".to_string())];
        let a = w.add_channel(s, "/a", "protobuf", &meta).unwrap();
        let mut written = Vec::new();
        for i in 0..100u32 {
            if i == 40 {
                let b = w.add_channel(s, "/b", "protobuf", &[]).unwrap();
                assert_eq!(b, 1);
            }
            let channel = if i >= 40 && i % 3 == 0 { 1 } else { a };
            let data = vec![i as u8; (i % 17) as usize];
            w.write(channel, i, 1_000 + u64::from(i) * 7, &data)
                .unwrap();
            written.push((channel, 1_000 + u64::from(i) * 7, data));
        }
        w.write_metadata(
            "haulmon.run_summary",
            &[("summary_json".into(), "{}".into())],
        )
        .unwrap();
        let bytes = w.finish().unwrap();

        let read: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (
                    m.channel.id,
                    m.log_time,
                    m.data.to_vec(),
                    m.channel.topic.clone(),
                )
            })
            .collect();
        assert_eq!(read.len(), written.len());
        for ((c, t, d, topic), (wc, wt, wd)) in read.iter().zip(&written) {
            assert_eq!((c, t, d), (wc, wt, wd));
            assert_eq!(topic, if *c == 0 { "/a" } else { "/b" });
        }
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let stats = summary.stats.as_ref().unwrap();
        assert_eq!(stats.message_count, 100);
        assert_eq!(stats.channel_count, 2);
        assert_eq!(stats.message_start_time, 1_000);
        assert_eq!(stats.message_end_time, 1_000 + 99 * 7);
        assert!(summary.chunk_indexes.len() > 3, "several chunks");
        assert_eq!(summary.channels[&0].metadata["truck"], "HT101");
        // Every chunk's message indexes point at its messages.
        let mut indexed = 0;
        for ci in &summary.chunk_indexes {
            for entries in summary.read_message_indexes(&bytes, ci).unwrap().values() {
                indexed += entries.len();
            }
        }
        assert_eq!(indexed, 100);
        assert_eq!(summary.metadata_indexes.len(), 1);
        let meta = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
        assert_eq!(meta.metadata["summary_json"], "{}");
    }

    #[test]
    fn an_empty_file_is_valid() {
        let bytes = McapWriter::new(Vec::new(), "test", 1, 1 << 20)
            .unwrap()
            .finish()
            .unwrap();
        assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 0);
        assert!(mcap::Summary::read(&bytes).unwrap().is_some());
    }
}
