//! Starting a growing output's write-back as it goes, so that the fsync that makes it durable at the end
//! (or at a report) waits for its last few MiB instead of all of it. On the synth week the recording's
//! 600 MB took 0.47 s to fsync and alerts.jsonl's 21 MB 0.25-0.48 s (behind the recording's pages),
//! both after the analysis was done.

use std::fs::File;

/// Ask the kernel to start writing the dirty pages of `file` from byte `from` to its end, without
/// waiting (Linux `sync_file_range` with `SYNC_FILE_RANGE_WRITE`; elsewhere nothing). Only a hint: its
/// failure changes nothing, the fsync later still makes the file durable.
pub fn start_write_back(file: &File, from: u64) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        // SAFETY: a system call on a file descriptor that `file` owns and keeps open for the call; no
        // memory is passed. nbytes 0 = to the end of the file.
        unsafe {
            libc::sync_file_range(
                file.as_raw_fd(),
                from.min(i64::MAX as u64) as libc::off64_t,
                0,
                libc::SYNC_FILE_RANGE_WRITE,
            );
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (file, from);
}
