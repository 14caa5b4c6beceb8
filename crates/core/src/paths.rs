//! Whether two paths name one file, so that a command never writes over what it reads or writes one
//! file twice (#37, found from outside: `replay --out DIR DIR/alerts.jsonl` truncated its own input and
//! reported an empty log; `site learn --out X --geojson X` left only the GeoJSON, and the next learn
//! could not read it as the previous network).
//!
//! Files that exist are compared by device and inode, so links, `..` and a second mount of the same
//! folder are seen through. A path with nothing there yet is compared by where it would be made: its
//! folder resolved (where it exists) and its name.

use std::os::unix::fs::MetadataExt as _;
use std::path::{Path, PathBuf};

/// Where a path leads: the file it names (device, inode), or the path a file would be made at.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Place {
    File { dev: u64, ino: u64 },
    Absent(PathBuf),
}

fn place(path: &Path) -> Place {
    if let Ok(m) = std::fs::metadata(path) {
        return Place::File {
            dev: m.dev(),
            ino: m.ino(),
        };
    }
    // A link to nothing yet: the file would be made where it points (found from outside: `--series
    // x.csv --profile xl.csv`, xl.csv a link to the absent x.csv, kept only one of them).
    let path = &follow_links(path);
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let resolved = match (absolute.parent(), absolute.file_name()) {
        (Some(dir), Some(name)) => std::fs::canonicalize(dir)
            .map(|d| d.join(name))
            .unwrap_or_else(|_| absolute.clone()),
        _ => absolute.clone(),
    };
    Place::Absent(resolved)
}

/// `path` with the links it ends in followed, also to nothing (at most 40, as the kernel's ELOOP).
fn follow_links(path: &Path) -> PathBuf {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::read_link(&p) {
            Ok(to) => {
                p = match p.parent() {
                    Some(dir) if to.is_relative() => dir.join(to),
                    _ => to,
                }
            }
            Err(_) => break,
        }
    }
    p
}

/// The path a command reads a log from: `-` is the process's standard input, which may be a file (`<
/// log.csv`) that an output named `/dev/stdin` would otherwise overwrite (found from outside).
pub fn input_path(log: &Path) -> &Path {
    if log.as_os_str() == "-" {
        Path::new("/dev/stdin")
    } else {
        log
    }
}

/// Refuse an input that lies in the folder a generator fills (`gen-log --out DIR`, `synth --out DIR`):
/// the files it makes there are named by truck and day, and one of them may be the input (found from
/// outside: `gen-log --out g --config g/HT101_2019-07-01.csv` wrote the log over its config).
pub fn refuse_inputs_in_folder(
    inputs: &[(String, &Path)],
    folder: &Path,
) -> Result<(), InOutputFolder> {
    let Ok(canonical) = std::fs::canonicalize(folder) else {
        // Not made yet: nothing is in it.
        return Ok(());
    };
    let places: Vec<Place> = inputs.iter().map(|(_, p)| place(p)).collect();
    let refused = |i: usize| InOutputFolder {
        input: inputs[i].0.clone(),
        folder: folder.display().to_string(),
    };
    for (i, (_, p)) in inputs.iter().enumerate() {
        if std::fs::canonicalize(p).is_ok_and(|p| p.starts_with(&canonical)) {
            return Err(refused(i));
        }
    }
    // An input reached from the folder by another name — a hard link, a link to it — is as much in
    // it (found from outside on #37: `gen-log --out g --config c.toml` with g/HT101_2019-07-01.csv a
    // hard link to c.toml wrote the log over the config). The generators' folders are a few levels
    // deep (`truth/`); the walk is bounded.
    let mut folders = vec![(canonical, 0)];
    let mut seen = 0usize;
    while let Some((dir, depth)) = folders.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            seen += 1;
            if seen > MAX_FOLDER_ENTRIES {
                return Ok(());
            }
            let path = entry.path();
            let here = place(&path);
            if let Some(i) = places
                .iter()
                .position(|p| matches!(p, Place::File { .. }) && *p == here)
            {
                return Err(refused(i));
            }
            if depth < 3 && entry.file_type().is_ok_and(|t| t.is_dir()) {
                folders.push((path, depth + 1));
            }
        }
    }
    Ok(())
}

/// The most entries of an output folder looked at for inputs reached from it by other names.
const MAX_FOLDER_ENTRIES: usize = 100_000;

/// An input inside a generator's output folder.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error(
    "{input} lies in the output folder {folder}, where the files made could be written over it: keep inputs outside it"
)]
pub struct InOutputFolder {
    pub input: String,
    pub folder: String,
}

/// Whether `a` and `b` name the same file (or would, once made).
pub fn same_file(a: &Path, b: &Path) -> bool {
    place(a) == place(b)
}

/// Two roles of a command given one file.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("{first} and {second} are the same file ({path}); {consequence}")]
pub struct SameFile {
    /// The first role, e.g. "the log HT101.csv".
    pub first: String,
    /// The second role, e.g. "the output alerts.jsonl".
    pub second: String,
    /// The path as the user gave the second role.
    pub path: String,
    /// What would have happened, e.g. "writing it would destroy the input before it is read".
    pub consequence: &'static str,
}

/// Refuse an output that is one of the inputs: it would be truncated or replaced while (or after) it is
/// read. Each item is (its role in words, its path; `-` given as [`input_path`]).
pub fn refuse_inputs_as_outputs(
    inputs: &[(String, &Path)],
    outputs: &[(String, &Path)],
) -> Result<(), SameFile> {
    // Only outputs that exist can already be an input; compare by identity.
    let inputs: Vec<(&String, Place)> = inputs
        .iter()
        .map(|(role, p)| (role, place(p)))
        .filter(|(_, pl)| matches!(pl, Place::File { .. }))
        .collect();
    for (out_role, out_path) in outputs {
        let out = place(out_path);
        if let Some((in_role, _)) = inputs.iter().find(|(_, pl)| *pl == out) {
            return Err(SameFile {
                first: (*in_role).clone(),
                second: out_role.clone(),
                path: out_path.display().to_string(),
                consequence: "writing the output would destroy the input",
            });
        }
    }
    Ok(())
}

/// Refuse two outputs that are one file: the second would replace the first. A device, FIFO or socket
/// is written through, not replaced: two outputs to `/dev/null` are fine (found from outside on #37).
pub fn refuse_equal_outputs(outputs: &[(String, &Path)]) -> Result<(), SameFile> {
    let places: Vec<Place> = outputs.iter().map(|(_, p)| place(p)).collect();
    let stream = |p: &Path| std::fs::metadata(p).is_ok_and(|m| !m.is_file() && !m.is_dir());
    for (i, a) in places.iter().enumerate() {
        if stream(outputs[i].1) {
            continue;
        }
        if let Some(j) = places[i + 1..].iter().position(|b| b == a) {
            let (second, path) = &outputs[i + 1 + j];
            return Err(SameFile {
                first: outputs[i].0.clone(),
                second: second.clone(),
                path: path.display().to_string(),
                consequence: "the second would replace the first",
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "haulmon-paths-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_file_is_itself_through_a_link_and_a_dot_dot_and_an_absent_path_by_its_folder() {
        let d = dir();
        let f = d.join("a.csv");
        std::fs::write(&f, "x").unwrap();
        let link = d.join("link.csv");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&f, &link).unwrap();
        assert!(same_file(&f, &link));
        std::fs::create_dir_all(d.join("sub")).unwrap();
        assert!(same_file(&f, &d.join("sub").join("..").join("a.csv")));
        assert!(!same_file(&f, &d.join("b.csv")));
        // Neither exists: the same place once made.
        assert!(same_file(
            &d.join("new.toml"),
            &d.join("sub").join("..").join("new.toml")
        ));
        assert!(!same_file(&d.join("new.toml"), &d.join("new.geojson")));
        // A link to nothing yet is where it points.
        std::os::unix::fs::symlink("new.csv", d.join("to-new.csv")).unwrap();
        assert!(same_file(&d.join("new.csv"), &d.join("to-new.csv")));
        // An input in a generator's folder, not one beside it.
        let inputs = [("--config c.toml".to_string(), f.as_path())];
        assert!(refuse_inputs_in_folder(&inputs, &d).is_err());
        assert!(refuse_inputs_in_folder(&inputs, &d.join("sub")).is_ok());
        assert!(refuse_inputs_in_folder(&inputs, &d.join("absent")).is_ok());
        // Reached from the folder by a hard link or a symlink to it.
        for (name, link) in [("hard", true), ("soft", false)] {
            let g = d.join(name);
            std::fs::create_dir_all(g.join("truth")).unwrap();
            let at = g.join("truth").join("HT101_2019-07-01.csv");
            if link {
                std::fs::hard_link(&f, &at).unwrap();
            } else {
                std::os::unix::fs::symlink(&f, &at).unwrap();
            }
            assert!(refuse_inputs_in_folder(&inputs, &g).is_err(), "{name}");
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_input_among_the_outputs_and_two_equal_outputs_are_named() {
        let d = dir().join("roles");
        std::fs::create_dir_all(&d).unwrap();
        let log = d.join("alerts.jsonl");
        std::fs::write(&log, "x").unwrap();
        let err = refuse_inputs_as_outputs(
            &[("the log alerts.jsonl".into(), log.as_path())],
            &[
                (
                    "the output summary.json".into(),
                    d.join("summary.json").as_path(),
                ),
                (
                    "the output alerts.jsonl".into(),
                    d.join("alerts.jsonl").as_path(),
                ),
            ],
        )
        .unwrap_err();
        assert_eq!(err.first, "the log alerts.jsonl");
        assert_eq!(err.second, "the output alerts.jsonl");
        // An absent input (a typo) is another error's business, not a clash.
        assert!(refuse_inputs_as_outputs(
            &[("the log".into(), d.join("none.csv").as_path())],
            &[("the output".into(), d.join("none.csv").as_path())],
        )
        .is_ok());
        let err = refuse_equal_outputs(&[
            ("--out".into(), d.join("net.toml").as_path()),
            ("--geojson".into(), d.join(".").join("net.toml").as_path()),
        ])
        .unwrap_err();
        assert_eq!(
            (err.first.as_str(), err.second.as_str()),
            ("--out", "--geojson")
        );
        assert!(refuse_equal_outputs(&[
            ("--out".into(), d.join("net.toml").as_path()),
            ("--geojson".into(), d.join("net.geojson").as_path()),
        ])
        .is_ok());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
