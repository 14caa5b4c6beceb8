//! Side files — a config, a site, a predictor file, a previous road network — are a few kilobytes to a
//! few megabytes of TOML. They are read with a bound, so that `/dev/zero`, a month's log or a stream
//! named as one by mistake is refused with one line instead of read until memory runs out (#37: each
//! of `--config`, `--predictors`, `--site` and `--previous` given `/dev/zero` ran until memory failed).
//! Pipes and process substitution (`--config <(…)`) still work: the bound is on what is read, not on
//! what the file says it holds.

use std::io::Read as _;
use std::path::Path;

/// The most a side file may hold: 16 MiB, some hundred times the largest learned network seen.
pub const MAX_SIDE_FILE_BYTES: u64 = 16 << 20;

/// The text of side file `path`, read to at most [`MAX_SIDE_FILE_BYTES`]; beyond it, an error of kind
/// `InvalidData` saying so (the caller names the file).
pub fn read_to_string(path: &Path) -> std::io::Result<String> {
    let mut text = String::new();
    std::fs::File::open(path)?
        .take(MAX_SIDE_FILE_BYTES + 1)
        .read_to_string(&mut text)?;
    if text.len() as u64 > MAX_SIDE_FILE_BYTES {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "more than {} MiB, the most a side file may hold (a log, a device or a stream given in its place?)",
                MAX_SIDE_FILE_BYTES >> 20
            ),
        ));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_at_the_bound_is_read_and_one_byte_more_is_refused() {
        let path =
            std::env::temp_dir().join(format!("haulmon-side-file-{}.toml", std::process::id()));
        let mut text = vec![b'#'; MAX_SIDE_FILE_BYTES as usize];
        std::fs::write(&path, &text).unwrap();
        assert_eq!(
            read_to_string(&path).unwrap().len() as u64,
            MAX_SIDE_FILE_BYTES
        );
        text.push(b'\n');
        std::fs::write(&path, &text).unwrap();
        let e = read_to_string(&path).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert!(e.to_string().contains("16 MiB"), "{e}");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn an_endless_device_is_refused_after_the_bound() {
        let e = read_to_string(Path::new("/dev/zero")).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData, "{e}");
    }
}
