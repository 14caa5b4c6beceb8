//! Durable file writes. Durable here means that what was written survives a power cut as a whole or not
//! at all: the new contents go to a temporary file beside the target, which is fsynced, renamed over the
//! target, and then the folder is fsynced so that the rename (the folder's entry) reaches the disk too.
//! A power cut leaves the old file or the new one, never an empty or half-written one, and a reader (the
//! feed on the live daemon's folder) never sees half a file.

use std::path::{Path, PathBuf};

/// Write `bytes` to `path` through `path` + ".tmp": the temporary file's contents reach the disk before
/// the rename, and the rename after it.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write as _;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let written = std::fs::File::create(&tmp).and_then(|mut f| {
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
