//! CSV records from a byte stream, fast for the quote-free rows VIMS exports are made of.
//!
//! A VIMS export row is ~125 bytes of short unquoted fields. The general CSV state machine (`csv_core`)
//! costs about one table step per byte, which on its own took a quarter of replay's time. This reader scans
//! eight bytes at a time for the delimiter, the record terminators and the quote character (SWAR: a few
//! integer operations per word find every matching byte). A row without a quote is split in place, with
//! no copy. A row that contains a quote is handed to `csv_core` from its first byte, so quoted fields,
//! doubled quotes and line breaks inside quotes still read exactly as the `csv` crate reads them.
//!
//! Conventions match the `csv` crate's defaults (which the reader used before): `\n`, `\r` and `\r\n` end a
//! record, blank lines are skipped, a UTF-8 byte-order mark at the start of the file is dropped, and rows
//! may have any number of fields. Line numbers count `\n` and name the line a record starts on.

use std::io::{self, Read};

/// Bytes read from the source at a time; a record longer than this grows the buffer (up to the record
/// limit).
const CHUNK: usize = 256 * 1024;

/// The read buffer of a file after a long record: smaller than [`CHUNK`], because the shrink copies
/// into it and so makes all of it resident (a fresh buffer's untouched pages are not), and a merge may
/// hold a thousand such files open (1,000 files of one 1 MiB row took 670 MB with a CHUNK each).
const AFTER_LONG: usize = 64 * 1024;

/// Field spans kept between records (a VIMS row has some 15 fields; a row of a million delimiters grows
/// the spans to 16 MB, given back after it).
const KEPT_FIELDS: usize = 4096;

/// Bytes of an over-long record kept, for rejected.csv (a quarter of the record limit when that is
/// less: what the reader surely holds when it sees the limit passed, however the input arrives).
pub const OVERLONG_KEPT: usize = 1024;

/// Bit k set where byte k of `chunk` is the delimiter, and where it ends or quotes a row (`\n`, `\r`,
/// `"`). On x86-64, SSE2 (part of the base instruction set, so always there): four byte compares and two
/// byte masks for all sixteen bytes.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn masks16(chunk: &[u8; 16], delimiter: u8) -> (u32, u32) {
    use std::arch::x86_64::{
        __m128i, _mm_cmpeq_epi8, _mm_loadu_si128, _mm_movemask_epi8, _mm_or_si128, _mm_set1_epi8,
    };
    // SAFETY: SSE2 is in every x86-64 CPU (the target's baseline, enabled at compile time), and `chunk`
    // is 16 readable bytes, which is all an unaligned load (`_mm_loadu_si128`) reads.
    let (delims, stops) = unsafe {
        let v = _mm_loadu_si128(chunk.as_ptr().cast::<__m128i>());
        let eq = |b: u8| _mm_cmpeq_epi8(v, _mm_set1_epi8(b as i8));
        let stop = _mm_or_si128(_mm_or_si128(eq(b'\n'), eq(b'\r')), eq(b'"'));
        (_mm_movemask_epi8(eq(delimiter)), _mm_movemask_epi8(stop))
    };
    let (delims, stops) = (delims as u32, stops as u32);
    (delims, stops)
}

/// The same masks one byte at a time, for other targets.
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn masks16(chunk: &[u8; 16], delimiter: u8) -> (u32, u32) {
    let mut delims = 0u32;
    let mut stops = 0u32;
    for (k, &b) in chunk.iter().enumerate() {
        delims |= ((b == delimiter) as u32) << k;
        stops |= ((b == b'\n' || b == b'\r' || b == b'"') as u32) << k;
    }
    (delims, stops)
}

/// A record's fields: where they live and their (start, end) spans there.
#[derive(Clone, Copy)]
pub struct Fields<'a> {
    bytes: &'a [u8],
    spans: &'a [(usize, usize)],
}

impl<'a> Fields<'a> {
    /// Field `i` (panics if `i` is not a field, like slice indexing).
    #[inline]
    pub fn get(&self, i: usize) -> &'a [u8] {
        let (s, e) = self.spans[i];
        &self.bytes[s..e]
    }

    /// Field `i` as its length and the eight bytes starting at its first byte (bytes past the field's end
    /// are whatever follows it), for word-at-a-time number parsing; `None` where eight bytes are not there.
    #[inline(always)]
    pub fn word(&self, i: usize) -> Option<(u64, usize)> {
        let (s, e) = self.spans[i];
        let bytes = self.bytes.get(s..s + 8)?;
        let word = u64::from_le_bytes(bytes.try_into().ok()?);
        Some((word, e - s))
    }
}

/// Where the current record's fields live.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Backing {
    /// In the read buffer, split in place (quote-free row).
    Buffer,
    /// In `csv_core`'s output (a row with quotes, unquoted by it).
    Unquoted,
}

pub struct Records<R> {
    src: R,
    buf: Vec<u8>,
    /// Unconsumed data is `buf[pos..len]`.
    pos: usize,
    len: usize,
    eof: bool,
    /// Bytes of the source before `buf[0]`.
    offset: u64,
    /// Line number of `buf[pos]`. A line ends at `\n`, `\r\n` or a lone `\r` (old Mac exports).
    next_line: u64,
    /// The last byte consumed was `\r`: a `\n` right after it ends no second line.
    after_cr: bool,
    started: bool,
    delimiter: u8,
    core: csv_core::Reader,
    unquoted: Vec<u8>,
    unquoted_ends: Vec<usize>,
    // The current record.
    backing: Backing,
    /// (start, end) of each field in the backing bytes.
    fields: Vec<(usize, usize)>,
    record_line: u64,
    terminated: bool,
    /// Longest record read whole, bytes; a longer one is read to its end but only its start is kept
    /// (see [`Records::overlong`]).
    max_record: usize,
    /// The current record was longer than `max_record`: its length in bytes (its one field is then its
    /// start, at most [`OVERLONG_KEPT`] bytes).
    overlong: Option<u64>,
    /// Most field spans a record holds; a record with more is counted, not split (see
    /// [`Records::too_many_fields`]).
    max_fields: usize,
    /// The current record had more than `max_fields` fields: how many (its one field is then its
    /// start, as for an over-long record).
    too_many_fields: Option<usize>,
    /// Where the scan of a row not yet ended in the buffer stopped (the next byte to look at, and the
    /// start of the field it is in): after a refill it goes on from there instead of from the row's
    /// start, so a long row arriving a pipe's 64 KiB at a time is scanned once (#37: from its start
    /// after every refill, quadratic in its length).
    resume: Option<(usize, usize)>,
    /// Bytes looked at by the in-place scan, for the test that keeps it linear.
    #[cfg(test)]
    scanned: u64,
}

/// Count in `line` the line that byte `b` ends, if it ends one: `\n` (unless right after `\r`) or `\r`.
fn line_end(line: &mut u64, after_cr: &mut bool, b: u8) {
    match b {
        b'\r' => {
            *line += 1;
            *after_cr = true;
        }
        b'\n' => {
            if !*after_cr {
                *line += 1;
            }
            *after_cr = false;
        }
        _ => *after_cr = false,
    }
}

impl<R: Read> Records<R> {
    pub fn new(src: R, delimiter: u8) -> Records<R> {
        Records {
            src,
            buf: vec![0; CHUNK],
            pos: 0,
            len: 0,
            eof: false,
            offset: 0,
            next_line: 1,
            after_cr: false,
            started: false,
            delimiter,
            core: csv_core::ReaderBuilder::new().delimiter(delimiter).build(),
            unquoted: vec![0; 1024],
            unquoted_ends: vec![0; 64],
            backing: Backing::Buffer,
            fields: Vec::with_capacity(32),
            record_line: 0,
            terminated: true,
            max_record: usize::MAX,
            overlong: None,
            max_fields: usize::MAX,
            too_many_fields: None,
            resume: None,
            #[cfg(test)]
            scanned: 0,
        }
    }

    /// Records longer than `bytes` are not read whole: memory stays bounded on a file without line ends.
    pub fn max_record(mut self, bytes: usize) -> Records<R> {
        self.max_record = bytes.max(1);
        self
    }

    /// The current record's length in bytes when it was longer than the limit (and not kept whole).
    pub fn overlong(&self) -> Option<u64> {
        self.overlong
    }

    /// Records with more than `n` fields are not split: their fields are counted and only their start
    /// is kept, as for an over-long record. A reader that knows the layout sets this after the header
    /// (a longer row cannot be accepted anyway), so that no row allocates megabytes of field spans: a
    /// merge keeps every file's reader open, and what the allocator keeps of such room stayed (#37:
    /// 1,000 files of one 1 MiB quoted row each held 360 MB after it).
    pub fn set_max_fields(&mut self, n: usize) {
        self.max_fields = n.max(1);
    }

    /// The current record's field count when it had more than the limit (and was not split).
    pub fn too_many_fields(&self) -> Option<usize> {
        self.too_many_fields
    }

    /// Number of fields in the current record.
    pub fn len(&self) -> usize {
        self.fields.len()
    }

    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }

    /// Field `i` of the current record (panics if `i >= len()`, like slice indexing).
    #[inline]
    pub fn field(&self, i: usize) -> &[u8] {
        let (s, e) = self.fields[i];
        &self.backing_bytes()[s..e]
    }

    /// The current record's fields, resolved once for a row's many field reads.
    #[inline]
    pub fn fields(&self) -> Fields<'_> {
        Fields {
            bytes: self.backing_bytes(),
            spans: &self.fields,
        }
    }

    fn backing_bytes(&self) -> &[u8] {
        match self.backing {
            Backing::Buffer => &self.buf,
            Backing::Unquoted => &self.unquoted,
        }
    }

    /// The line the current record starts on (1-based).
    pub fn line(&self) -> u64 {
        self.record_line
    }

    /// Whether the current record ended with a line terminator (false only for a last line cut short).
    pub fn terminated(&self) -> bool {
        self.terminated
    }

    /// Bytes of the source consumed so far.
    /// What the records are read from.
    pub fn source_mut(&mut self) -> &mut R {
        &mut self.src
    }

    pub fn source(&self) -> &R {
        &self.src
    }

    pub fn byte_position(&self) -> u64 {
        self.offset + self.pos as u64
    }

    /// The current record's fields re-joined with the delimiter (the row itself, for a quote-free row).
    pub fn joined(&self) -> Vec<u8> {
        let mut out = Vec::new();
        for i in 0..self.len() {
            if i > 0 {
                out.push(self.delimiter);
            }
            out.extend_from_slice(self.field(i));
        }
        out
    }

    /// Read the next record; `false` at the end of the input.
    pub fn read(&mut self) -> io::Result<bool> {
        if !self.started {
            self.started = true;
            self.fill_at_least(3)?;
            if self.buf[self.pos..self.len].starts_with(b"\xEF\xBB\xBF") {
                self.pos += 3;
            }
        }
        // Skip blank lines (csv_core does the same).
        loop {
            while self.pos < self.len && matches!(self.buf[self.pos], b'\n' | b'\r') {
                self.count_line_end(self.buf[self.pos]);
                self.pos += 1;
            }
            if self.pos < self.len {
                break;
            }
            if !self.refill()? {
                return Ok(false);
            }
        }
        self.release_room();
        self.record_line = self.next_line;
        self.overlong = None;
        self.too_many_fields = None;
        self.resume = None;
        loop {
            match self.split_in_place() {
                Scan::Record => return Ok(true),
                Scan::Quoted => {
                    self.resume = None;
                    return self.read_quoted();
                }
                Scan::NeedMore => {
                    // Too long to buffer whole: csv_core reads it to its end, keeping only its start.
                    if self.len - self.pos > self.max_record {
                        self.resume = None;
                        return self.read_quoted();
                    }
                    if !self.refill()? {
                        // End of input inside a row: the row ends here, unterminated.
                        self.resume = None;
                        self.split_to_end();
                        return Ok(true);
                    }
                }
            }
        }
    }

    /// Split the row at `buf[pos..]` on the delimiter, if its terminator is buffered and it has no quote
    /// (going on from where the last scan of this row stopped, if it had to wait for more input).
    fn split_in_place(&mut self) -> Scan {
        let delimiter = self.delimiter;
        let max_fields = self.max_fields;
        let buf = &self.buf[..self.len];
        let fields = &mut self.fields;
        let (mut i, mut field_start) = match self.resume.take() {
            Some(at) => at,
            None => {
                fields.clear();
                (self.pos, self.pos)
            }
        };
        #[cfg(test)]
        let scan_start = i;
        while let Some(chunk) = buf.get(i..i + 16) {
            let chunk: &[u8; 16] = chunk.try_into().expect("16 bytes");
            let (mut delims, stops) = masks16(chunk, delimiter);
            let stop_at = stops.trailing_zeros() as usize; // 32 when none
            if stop_at < 16 {
                // Only the delimiters before the stop belong to this row.
                delims &= (1u32 << stop_at) - 1;
            }
            while delims != 0 {
                let at = i + delims.trailing_zeros() as usize;
                fields.push((field_start, at));
                field_start = at + 1;
                delims &= delims - 1;
            }
            if stop_at < 16 {
                #[cfg(test)]
                {
                    self.scanned += (i + stop_at - scan_start) as u64;
                }
                return self.finish_row(field_start, i + stop_at);
            }
            // More fields than a row may hold: csv_core counts them (a compare per 16 bytes).
            if fields.len() > max_fields {
                return Scan::Quoted;
            }
            i += 16;
        }
        while let Some(&b) = buf.get(i) {
            if b == delimiter {
                if fields.len() > max_fields {
                    return Scan::Quoted;
                }
                fields.push((field_start, i));
                field_start = i + 1;
            } else if matches!(b, b'\n' | b'\r' | b'"') {
                #[cfg(test)]
                {
                    self.scanned += (i - scan_start) as u64;
                }
                return self.finish_row(field_start, i);
            }
            i += 1;
        }
        #[cfg(test)]
        {
            self.scanned += (i - scan_start) as u64;
        }
        // Every byte up to the end of the buffer is looked at (the tail byte by byte).
        self.resume = Some((i, field_start));
        Scan::NeedMore
    }

    /// The row's terminator or quote is at `stop`.
    fn finish_row(&mut self, field_start: usize, stop: usize) -> Scan {
        // A quote, a row longer than the limit or of more fields: csv_core reads it, from the row's
        // start at `pos`.
        if self.buf[stop] == b'"'
            || stop - self.pos > self.max_record
            || self.fields.len() >= self.max_fields
        {
            return Scan::Quoted;
        }
        self.fields.push((field_start, stop));
        // The row's bytes before the stop hold no line end; the byte before it is not `\r`.
        self.after_cr = false;
        self.count_line_end(self.buf[stop]);
        self.pos = stop + 1;
        self.backing = Backing::Buffer;
        self.terminated = true;
        Scan::Record
    }

    /// Count the line a consumed byte ends, if it ends one.
    fn count_line_end(&mut self, b: u8) {
        line_end(&mut self.next_line, &mut self.after_cr, b);
    }

    /// At end of input: the rest of the buffer is one unterminated row.
    fn split_to_end(&mut self) {
        self.fields.clear();
        let mut field_start = self.pos;
        for i in self.pos..self.len {
            if self.buf[i] == self.delimiter {
                self.fields.push((field_start, i));
                field_start = i + 1;
            }
        }
        self.fields.push((field_start, self.len));
        self.pos = self.len;
        self.backing = Backing::Buffer;
        self.terminated = false;
    }

    /// Read the row at `buf[pos..]` with csv_core (it has quotes, or is longer than the limit). A row
    /// longer than the limit is read to its end as the csv crate would read it, but only its start
    /// ([`Records::kept_bytes`]) is kept: memory stays bounded, and neither where it ends nor what is
    /// kept depends on how the input arrives.
    fn read_quoted(&mut self) -> io::Result<bool> {
        use csv_core::ReadRecordResult as R;
        let (mut nout, mut nends) = (0, 0);
        // Field ends dropped, past the field limit.
        let mut dropped_ends = 0;
        let start = self.byte_position();
        let mut kept: Option<Vec<u8>> = None;
        loop {
            if kept.is_none() && self.byte_position() - start > self.max_record as u64 {
                kept = Some(self.joined_prefix(nout, nends));
            }
            let input = &self.buf[self.pos..self.len];
            let (res, nin, o, e) = self.core.read_record(
                input,
                &mut self.unquoted[nout..],
                &mut self.unquoted_ends[nends..],
            );
            for &b in &input[..nin] {
                line_end(&mut self.next_line, &mut self.after_cr, b);
            }
            self.pos += nin;
            nout += o;
            nends += e;
            match res {
                R::InputEmpty => {
                    // At the end of the input the next turn passes csv_core an empty slice, which tells it
                    // the input ended; it then closes the row (Record) or reports End. An empty slice is
                    // never answered with InputEmpty, but if it were, the row ends here.
                    if input.is_empty() {
                        break;
                    }
                    self.refill()?;
                }
                // Past the limit the output is dropped as it comes.
                R::OutputFull if kept.is_some() => nout = 0,
                R::OutputFull => {
                    let n = self.unquoted.len() * 2;
                    self.unquoted.resize(n, 0);
                }
                R::OutputEndsFull if kept.is_none() && nends <= self.max_fields => {
                    let n = self.unquoted_ends.len() * 2;
                    self.unquoted_ends.resize(n, 0);
                }
                // Past a limit the ends are only counted.
                R::OutputEndsFull => {
                    if kept.is_none() {
                        kept = Some(self.joined_prefix(nout, nends));
                    }
                    dropped_ends += nends;
                    nends = 0;
                }
                R::Record => break,
                R::End => return Ok(false),
            }
        }
        if self.pos < self.len || !self.eof {
            self.terminated = true;
        } else {
            // Consumed to the end of the input: terminated only if the last byte ended a line.
            self.terminated = self.len > 0 && matches!(self.buf[self.len - 1], b'\n' | b'\r');
        }
        let length = self.byte_position() - start;
        if kept.is_none() && (length > self.max_record as u64 || nends > self.max_fields) {
            kept = Some(self.joined_prefix(nout, nends));
        }
        self.fields.clear();
        self.backing = Backing::Unquoted;
        // csv_core ends a row's last field too: its ends are the row's field count.
        let field_count = dropped_ends + nends;
        if let Some(kept) = kept {
            if length > self.max_record as u64 {
                self.overlong = Some(length);
            } else {
                self.too_many_fields = Some(field_count);
            }
            self.unquoted[..kept.len()].copy_from_slice(&kept);
            self.fields.push((0, kept.len()));
            return Ok(true);
        }
        let mut s = 0;
        for &e in &self.unquoted_ends[..nends] {
            self.fields.push((s, e));
            s = e;
        }
        self.backing = Backing::Unquoted;
        Ok(true)
    }

    /// The first [`Records::kept_bytes`] of csv_core's output so far (`nout` bytes, `nends` field ends),
    /// the fields joined with the delimiter again.
    fn joined_prefix(&self, nout: usize, nends: usize) -> Vec<u8> {
        let ends = &self.unquoted_ends[..nends];
        // The fields ended so far, then the one csv_core is still reading, if it has begun one.
        let last = ends.last().copied().unwrap_or(0);
        let reading = (nends == 0 || nout > last).then_some(nout);
        let mut out = Vec::new();
        let mut start = 0;
        for (i, &end) in ends.iter().chain(reading.iter()).enumerate() {
            if i > 0 {
                out.push(self.delimiter);
            }
            out.extend_from_slice(&self.unquoted[start..end]);
            start = end;
            if out.len() >= self.kept_bytes() {
                break;
            }
        }
        out.truncate(self.kept_bytes());
        out
    }

    /// How much of an over-long record is kept.
    fn kept_bytes(&self) -> usize {
        OVERLONG_KEPT.min(self.max_record / 4)
    }

    /// Give back the room a long record grew (the buffer, the field spans, csv_core's output) once it
    /// is done: a merge keeps every file's reader, and each kept the room of its longest line (found
    /// from outside on #37: 350 files with one 1 MiB line of commas each aborted within 2 GB, 16 bytes
    /// of spans per field). Only when the room is well beyond a usual row's, so this costs a few
    /// compares a row.
    #[inline]
    fn release_room(&mut self) {
        if self.buf.len() > CHUNK && self.len - self.pos <= AFTER_LONG {
            self.shrink_buffer();
        }
        if self.fields.capacity() > KEPT_FIELDS {
            self.fields = Vec::with_capacity(32);
        }
        if self.unquoted.len() > CHUNK || self.unquoted_ends.len() > KEPT_FIELDS {
            self.unquoted = vec![0; 1024];
            self.unquoted_ends = vec![0; 64];
        }
    }

    /// The unconsumed bytes moved to the front of a buffer of [`AFTER_LONG`].
    #[cold]
    fn shrink_buffer(&mut self) {
        self.buf.copy_within(self.pos..self.len, 0);
        self.offset += self.pos as u64;
        self.len -= self.pos;
        self.pos = 0;
        self.buf.truncate(AFTER_LONG);
        self.buf.shrink_to_fit();
    }

    /// Move the unconsumed bytes to the front and read more after them (growing the buffer when one row
    /// fills it). `false` when the source has nothing more.
    fn refill(&mut self) -> io::Result<bool> {
        if self.eof {
            return Ok(false);
        }
        if self.pos > 0 {
            self.buf.copy_within(self.pos..self.len, 0);
            self.offset += self.pos as u64;
            self.len -= self.pos;
            // A row's scan in progress moves with it. Only a row's first refill moves it (the row then
            // starts the buffer), so this costs at most one pass over the fields of one buffer.
            if let Some((i, field_start)) = &mut self.resume {
                *i -= self.pos;
                *field_start -= self.pos;
                for (a, b) in &mut self.fields {
                    *a -= self.pos;
                    *b -= self.pos;
                }
            }
            self.pos = 0;
        }
        if self.len == self.buf.len() {
            let n = self.buf.len() * 2;
            self.buf.resize(n, 0);
        }
        loop {
            match self.src.read(&mut self.buf[self.len..]) {
                Ok(0) => {
                    self.eof = true;
                    return Ok(false);
                }
                Ok(n) => {
                    self.len += n;
                    return Ok(true);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
        }
    }

    fn fill_at_least(&mut self, n: usize) -> io::Result<()> {
        while self.len - self.pos < n && self.refill()? {}
        Ok(())
    }
}

enum Scan {
    Record,
    Quoted,
    NeedMore,
}

#[cfg(test)]
mod tests {
    use super::Records;
    use std::io::Read;

    /// A reader that hands out `chunk` bytes at a time (as a pipe does): it exercises every refill path.
    struct Trickle<'a>(&'a [u8], usize);
    impl Read for Trickle<'_> {
        fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
            let n = self.0.len().min(out.len()).min(self.1);
            out[..n].copy_from_slice(&self.0[..n]);
            self.0 = &self.0[n..];
            Ok(n)
        }
    }

    /// #37 item 8: one long row arriving a pipe's worth at a time is scanned once. On 0bddbb9 each
    /// refill scanned the row again from its start: a 4 MiB row read 4 KiB at a time was scanned some
    /// 2 GB (1,024 refills), a 64 MiB one through a pipe took minutes.
    #[test]
    fn a_long_row_through_a_pipe_is_scanned_once() {
        let fields = 1 << 20;
        let mut input = b"a,b\n".to_vec();
        for k in 0..fields {
            input.extend_from_slice(if k % 2 == 0 { b"xyz," } else { b"1.5," });
        }
        input.extend_from_slice(b"end\n7,8\n");
        let mut r = Records::new(Trickle(&input, 4096), b',').max_record(64 << 20);
        assert!(r.read().unwrap());
        assert!(r.read().unwrap());
        assert_eq!((r.len(), r.line(), r.overlong()), (fields + 1, 2, None));
        assert_eq!(
            (r.field(0), r.field(1), r.field(fields)),
            (&b"xyz"[..], &b"1.5"[..], &b"end"[..])
        );
        assert!(r.read().unwrap());
        assert_eq!((r.len(), r.field(1), r.line()), (2, &b"8"[..], 3));
        assert!(!r.read().unwrap());
        let len = input.len() as u64;
        assert!(r.scanned <= 2 * len, "scanned {} bytes of {len}", r.scanned);
    }

    /// A row of more fields than the limit is counted, not split, quoted or not and however it
    /// arrives: its spans stay within the limit (#37: a 1 MiB row of commas took 16 MB of spans, and
    /// 1,000 files open at once of one such quoted row each held 360 MB after it). The rows after it
    /// read as before.
    #[test]
    fn a_row_of_too_many_fields_is_counted_not_split() {
        let fields = 100_000;
        for quote in [false, true] {
            for chunk in [7, 4096, 1 << 20] {
                let mut input = b"a,b\n".to_vec();
                for _ in 0..fields - 1 {
                    input.extend_from_slice(if quote { b"\"x\"," } else { b"x," });
                }
                input.extend_from_slice(b"end\n7,8\n1,2,3\n");
                let mut r = Records::new(Trickle(&input, chunk), b',').max_record(1 << 20);
                assert!(r.read().unwrap());
                r.set_max_fields(64);
                assert!(r.read().unwrap());
                let what = format!("quote {quote}, chunk {chunk}");
                assert_eq!(r.too_many_fields(), Some(fields), "{what}");
                assert_eq!((r.line(), r.overlong()), (2, None), "{what}");
                assert!(
                    r.fields.capacity() <= 256,
                    "{what}: {}",
                    r.fields.capacity()
                );
                assert!(
                    r.unquoted_ends.len() <= 256,
                    "{what}: {}",
                    r.unquoted_ends.len()
                );
                // Its start is kept, for rejected.csv.
                assert!(r.joined().starts_with(b"x,x,x"), "{what}");
                assert!(r.joined().len() <= super::OVERLONG_KEPT, "{what}");
                assert!(r.read().unwrap());
                assert_eq!((r.len(), r.field(1), r.line()), (2, &b"8"[..], 3), "{what}");
                assert_eq!(r.too_many_fields(), None, "{what}");
                // Within the limit, more fields than the header's are split as before.
                assert!(r.read().unwrap());
                assert_eq!(
                    (r.len(), r.field(2), r.too_many_fields()),
                    (3, &b"3"[..], None)
                );
                assert!(!r.read().unwrap());
            }
        }
        // At the limit a row is split; one field more and it is counted, its start kept.
        for quote in [false, true] {
            let field = if quote { "\"x\"" } else { "x" };
            let row = |n: usize| vec![field; n].join(",");
            let input = format!("a,b\n{}\n{}\n", row(64), row(65));
            let mut r = Records::new(Trickle(input.as_bytes(), 4096), b',');
            assert!(r.read().unwrap());
            r.set_max_fields(64);
            assert!(r.read().unwrap());
            assert_eq!((r.len(), r.too_many_fields()), (64, None), "quote {quote}");
            assert!(r.read().unwrap());
            assert_eq!(
                (r.len(), r.too_many_fields()),
                (1, Some(65)),
                "quote {quote}"
            );
            assert_eq!(
                r.joined(),
                vec!["x"; 65].join(",").into_bytes(),
                "quote {quote}"
            );
        }
    }

    /// Every record as fields, with its line and whether it was terminated.
    fn read_all(input: &[u8], chunk: usize) -> Vec<(u64, bool, Vec<String>)> {
        let mut r = Records::new(Trickle(input, chunk), b',');
        let mut out = Vec::new();
        while r.read().unwrap() {
            let fields = (0..r.len())
                .map(|i| String::from_utf8_lossy(r.field(i)).into_owned())
                .collect();
            out.push((r.line(), r.terminated(), fields));
        }
        out
    }

    /// The same records as the `csv` crate with the settings the log reader used to have (the oracle).
    fn csv_crate(input: &[u8]) -> Vec<(u64, Vec<String>)> {
        let mut r = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .from_reader(input);
        let mut rec = csv::ByteRecord::new();
        let mut out = Vec::new();
        while r.read_byte_record(&mut rec).unwrap() {
            let fields = rec
                .iter()
                .map(|f| String::from_utf8_lossy(f).into_owned())
                .collect();
            out.push((rec.position().unwrap().line(), fields));
        }
        out
    }

    /// Records of `input` read `chunk` bytes at a time with a record limit: (line, overlong length,
    /// fields).
    fn read_capped(
        input: &[u8],
        chunk: usize,
        max: usize,
    ) -> Vec<(u64, Option<u64>, Vec<Vec<u8>>)> {
        let mut r = Records::new(Trickle(input, chunk), b',').max_record(max);
        let mut out = Vec::new();
        while r.read().unwrap() {
            let fields = (0..r.len()).map(|i| r.field(i).to_vec()).collect();
            out.push((r.line(), r.overlong(), fields));
        }
        out
    }

    /// Line numbers with every line end the format allows, however the input arrives: `\n`, `\r\n`
    /// and a lone `\r` each end one line, in plain and quoted rows, and blank lines count. Found by the
    /// `records` fuzz target: rows ended by a lone `\r` all had the first one's line number, so an
    /// old-Mac export's rejected rows were all "line 1".
    #[test]
    fn every_line_end_counts_one_line() {
        let input = b"a,b\r1,2\r\n\"q\rq\",3\r\r5,6\n\n8,9\r\n10,11";
        // The quoted row spans lines 3 and 4 (a `\r` inside its quotes), then a blank line 5.
        let want = [1, 2, 3, 6, 8, 9];
        for chunk in [1, 2, 3, 7, 4096] {
            let lines: Vec<u64> = read_capped(input, chunk, 1000)
                .iter()
                .map(|r| r.0)
                .collect();
            assert_eq!(lines, want, "chunk {chunk}");
        }
    }

    /// A row longer than the limit, plain or quoted, is one record of its first bytes, and the next
    /// line reads as ever, with its own line number, however the input arrives.
    #[test]
    fn an_overlong_row_is_skipped_to_its_line_end() {
        let long = "x,".repeat(3000);
        // Empty fields first: their delimiters are kept too.
        let empty_first = format!(",,{}", ",x".repeat(3000));
        let quoted = format!("\"{}\nstill quoted\",b", "y".repeat(5000));
        for row in [long.as_str(), empty_first.as_str(), quoted.as_str()] {
            let input = format!("a,b\n{row}\n1,2\n");
            for chunk in [1, 7, 64, 4096, 1 << 20] {
                let got = read_capped(input.as_bytes(), chunk, 1000);
                assert_eq!(got.len(), 3, "chunk {chunk}");
                assert_eq!(got[0], (1, None, vec![b"a".to_vec(), b"b".to_vec()]));
                let (line, overlong, fields) = &got[1];
                assert_eq!(*line, 2);
                // The whole row and its line end, quotes respected, as the csv crate reads it.
                assert_eq!(*overlong, Some(row.len() as u64 + 1), "chunk {chunk}");
                assert_eq!(fields.len(), 1);
                // Its first bytes, as the csv crate unquotes them.
                let unquoted: Vec<u8> = row.bytes().filter(|&b| b != b'"').take(1000 / 4).collect();
                assert_eq!(fields[0].len(), unquoted.len(), "chunk {chunk}");
                assert_eq!(fields[0], unquoted, "chunk {chunk}");
                let next_line = if row.contains('\n') { 4 } else { 3 };
                let last = got.last().unwrap();
                assert_eq!(last.0, next_line, "chunk {chunk}: {got:?}");
                assert_eq!(last.2, vec![b"1".to_vec(), b"2".to_vec()]);
            }
        }
        // Rows within the limit read as without one.
        let input = b"a,b\n\"q,1\",2\n3,4";
        let got: Vec<_> = read_capped(input, 3, 256)
            .into_iter()
            .map(|r| r.2)
            .collect();
        assert_eq!(
            got,
            read_capped(input, 3, usize::MAX)
                .into_iter()
                .map(|r| r.2)
                .collect::<Vec<_>>()
        );
    }

    #[test]
    fn reads_what_the_csv_crate_reads() {
        let cases: [&[u8]; 12] = [
            b"a,b,c\n1,2,3\n",
            b"a,b,c\r\n1,2,3\r\n4,5,6",
            b"\xEF\xBB\xBFa,b\n1,2\n",
            b"a,b\n\n\n1,2\n\r\n3,4\n",
            b"site,\"quoted, with comma\",x\n\"a\"\"b\",2,3\n4,5,6\n",
            b"a,\"two\nlines\",c\n1,2,3\n",
            b"only one field\n,\n,,\n",
            b"1234567,89012345,6789,0123456789abcdef,x\nlong,row,with,many,fields,1,2,3,4,5,6,7,8,9,10\n",
            b"cut,short,la",
            b"quote at end,\"open",
            b"a\rb\rc",
            b"",
        ];
        for case in cases {
            let want = csv_crate(case);
            for chunk in [1, 3, 7, 8, 9, 64, 1 << 20] {
                let got = read_all(case, chunk);
                let fields: Vec<_> = got.iter().map(|(_, _, f)| f.clone()).collect();
                let want_fields: Vec<_> = want.iter().map(|(_, f)| f.clone()).collect();
                assert_eq!(
                    fields,
                    want_fields,
                    "{:?} chunk {chunk}",
                    String::from_utf8_lossy(case)
                );
                // The csv crate names the line where it began looking for a record: after a blank line
                // or the `\r` of a `\r\n`, that is the line before the record's. This reader names the
                // line the record starts on, so lines are compared only where the two agree by design.
                if !case.contains(&b'\r') && !case.windows(2).any(|w| w == b"\n\n") {
                    let lines: Vec<_> = got.iter().map(|(l, _, _)| *l).collect();
                    let want_lines: Vec<_> = want.iter().map(|(l, _)| *l).collect();
                    assert_eq!(lines, want_lines, "{:?}", String::from_utf8_lossy(case));
                }
            }
        }
    }

    #[test]
    fn knows_an_unterminated_last_row() {
        let got = read_all(b"a,b\n1,2\n3,", 4);
        assert_eq!(
            got.iter().map(|(_, t, _)| *t).collect::<Vec<_>>(),
            [true, true, false]
        );
        let got = read_all(b"a,b\n1,2\n", 4);
        assert!(got.iter().all(|(_, t, _)| *t));
        let got = read_all(b"a,\"b\"\n1,\"2", 4);
        assert_eq!(
            got.iter().map(|(_, t, _)| *t).collect::<Vec<_>>(),
            [true, false]
        );
        let got = read_all(b"a,\"b\"\n1,\"2\"\n", 4);
        assert!(got.iter().all(|(_, t, _)| *t));
    }

    #[test]
    fn counts_lines_past_blank_lines_crlf_and_quoted_breaks() {
        let lines =
            |input: &[u8]| -> Vec<u64> { read_all(input, 5).iter().map(|(l, _, _)| *l).collect() };
        assert_eq!(lines(b"h\n\n1\n\"x\ny\"\n2\n"), [1, 3, 4, 6]);
        assert_eq!(lines(b"h\r\n1\r\n\r\n2\r\n"), [1, 2, 4]);
    }
}
