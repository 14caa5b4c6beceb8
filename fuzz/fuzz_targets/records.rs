//! The CSV record reader on any bytes: no panic, memory bounded by the record limit, positions that only
//! move forward and stay within the input.
#![no_main]

use haulmon_ingest::records::Records;
use libfuzzer_sys::fuzz_target;

/// Small, so that the over-long path runs often.
const MAX_RECORD: usize = 512;

fuzz_target!(|data: &[u8]| {
    // The first byte picks the delimiter, as configs do (comma, semicolon, tab, or any byte).
    let (delimiter, body) = match data.split_first() {
        Some((&d, rest)) => (d, rest),
        None => (b',', data),
    };
    let mut r = Records::new(body, delimiter).max_record(MAX_RECORD);
    let mut last_line = 0;
    let mut last_pos = 0;
    while let Ok(true) = r.read() {
        assert!(r.line() > last_line, "line numbers go forward");
        last_line = r.line();
        let pos = r.byte_position();
        assert!(
            pos >= last_pos && pos <= body.len() as u64,
            "{pos} of {}",
            body.len()
        );
        last_pos = pos;
        let kept: usize = (0..r.len()).map(|i| r.field(i).len()).sum();
        match r.overlong() {
            // An over-long record keeps only its start.
            Some(_) => assert!(kept <= MAX_RECORD, "{kept} bytes kept"),
            None => assert!(
                kept <= MAX_RECORD + r.len(),
                "{kept} bytes in a whole record"
            ),
        }
        let _ = r.joined();
    }
});
