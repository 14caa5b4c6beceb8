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

/// fsync the folder holding `path`, so that a rename or a new file in it survives a power cut.
pub fn sync_dir(path: &Path) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::File::open(dir)?.sync_all()
}
