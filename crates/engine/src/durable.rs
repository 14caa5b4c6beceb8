//! Durable file writes. Durable here means that what was written survives a power cut as a whole or not
//! at all: the new contents go to a temporary file beside the target, which is fsynced, renamed over the
//! target, and then the folder is fsynced so that the rename (the folder's entry) reaches the disk too.
//! A power cut leaves the old file or the new one, never an empty or half-written one, and a reader (the
//! feed on the live daemon's folder) never sees half a file.

use std::path::{Path, PathBuf};

/// Write `bytes` to `path`. A symlink is followed to what it names (the link stays). Where that is a
/// regular file or nothing yet, the bytes go through a temporary file beside it + ".tmp": its contents
/// reach the disk before the rename, and the rename after it. Where it is a device, a FIFO or a socket,
/// the bytes are written to it as to any file, and its error (a full device, a FIFO without a reader)
/// is the answer: nothing is ever renamed over it (#37: `site learn --out /dev/full` left a regular
/// file where the device was, and a symlink was replaced by a file instead of writing to its target).
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write as _;
    let path = &resolve_links(path)?;
    if let Ok(m) = std::fs::metadata(path) {
        if !m.is_file() && !m.is_dir() {
            use std::os::unix::fs::OpenOptionsExt as _;
            // O_NONBLOCK: a FIFO nobody reads is refused (ENXIO) rather than waited on for good.
            let mut f = std::fs::OpenOptions::new()
                .write(true)
                .custom_flags(libc::O_NONBLOCK)
                .open(path)
                .map_err(|e| match e.raw_os_error() {
                    Some(libc::ENXIO) => std::io::Error::new(
                        e.kind(),
                        "a FIFO that nobody reads (or a device without its driver)",
                    ),
                    _ => e,
                })?;
            // Opened: now blocking, so a FIFO's reader takes it all at its own pace (non-blocking
            // writes stopped at the pipe's 64 KiB with EAGAIN: a cut segments.json, #37's attack).
            use std::os::fd::AsRawFd as _;
            // SAFETY: fcntl on a descriptor this function owns; F_GETFL/F_SETFL take and give flags.
            unsafe {
                let fd = f.as_raw_fd();
                let flags = libc::fcntl(fd, libc::F_GETFL);
                if flags < 0 || libc::fcntl(fd, libc::F_SETFL, flags & !libc::O_NONBLOCK) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            return f.write_all(bytes).and_then(|()| f.flush());
        }
    }
    let tmp = temporary_path(path);
    // A stale temporary (a crash between create and rename) is unlinked, and the new one made only if
    // nothing is there: `create` followed a link or a second name put in its place and truncated what
    // it named (found from outside on #37: OUT/segments.json.tmp linked to a log overwrote the log).
    match std::fs::remove_file(&tmp) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    let written = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .and_then(|mut f| {
            f.write_all(bytes)?;
            f.sync_all()
        });
    if let Err(e) = written.and_then(|()| std::fs::rename(&tmp, path)) {
        // A full disk: the half-written temporary file would only take the room the retry needs.
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    sync_dir(path)
}

/// The temporary file [`write_atomically`] writes `path` through (`path` with its links followed,
/// + ".tmp"): a command refuses an input by that name too, which the write would unlink.
pub fn temporary_path(path: &Path) -> PathBuf {
    let mut tmp = resolve_links(path)
        .unwrap_or_else(|_| path.to_path_buf())
        .into_os_string();
    tmp.push(".tmp");
    PathBuf::from(tmp)
}

/// `path` with the symlinks it ends in followed (those of its folders are the folder's business: a
/// rename within the folder goes through them); a link to nothing yet gives what it names.
fn resolve_links(path: &Path) -> std::io::Result<PathBuf> {
    let mut p = path.to_path_buf();
    // As the kernel's limit (ELOOP) for a path's links.
    for _ in 0..40 {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let to = std::fs::read_link(&p)?;
                p = match p.parent() {
                    Some(dir) if to.is_relative() => dir.join(to),
                    _ => to,
                };
            }
            _ => return Ok(p),
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        "too many levels of symbolic links",
    ))
}

/// Open `path` to read it only if it is a regular file (a symlink to one is fine): a FIFO put in its
/// place would block `open` until a writer came, and the reader (the feed's folder watcher) with it
/// (found from outside: a FIFO as summary.json stopped every reload until a restart); a device or
/// socket is no file to read either. The open does not block (O_NONBLOCK, which reads of a regular file
/// ignore); anything else is `InvalidInput`, "not a regular file".
pub fn open_regular(path: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt as _;
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    if !f.metadata()?.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a regular file",
        ));
    }
    Ok(f)
}

/// [`open_regular`] and read it all as UTF-8.
pub fn read_regular_to_string(path: &Path) -> std::io::Result<String> {
    use std::io::Read as _;
    let mut text = String::new();
    open_regular(path)?.read_to_string(&mut text)?;
    Ok(text)
}

/// fsync the folder holding `path`, so that a rename or a new file in it survives a power cut.
pub fn sync_dir(path: &Path) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::File::open(dir)?.sync_all()
}

/// Make what was written to `f` durable: `fsync` (`data_only`: `fdatasync`). A FIFO, a socket or a
/// device in an output's place (`/dev/null`, a pipe to another program) has nothing to make durable and
/// answers EINVAL: that is no failure (found from outside on #37: a replay whose alerts.jsonl was a link
/// to /dev/null wrote everything and then failed with "Invalid argument").
pub fn sync_file(f: &std::fs::File, data_only: bool) -> std::io::Result<()> {
    let synced = if data_only {
        f.sync_data()
    } else {
        f.sync_all()
    };
    match synced {
        Err(e) if e.kind() == std::io::ErrorKind::InvalidInput && !f.metadata()?.is_file() => {
            Ok(())
        }
        other => other,
    }
}
