//! Hostile input, second pass (#37): what the program is given from outside — site and config files,
//! logs, side files, command-line numbers — is refused with one clear line naming it, or taken within
//! bounded memory and time; never a panic, an abort or memory without bound.

use std::path::Path;

use crate::common::haulmon;

/// `dir`/site.toml holding `site`, and `dir`/c.toml naming it as `segments.site`; returns the config's path.
fn config_naming_site(dir: &Path, site: &str) -> std::path::PathBuf {
    let site_path = dir.join("site.toml");
    std::fs::write(&site_path, site).unwrap();
    let config = dir.join("c.toml");
    std::fs::write(
        &config,
        format!("[segments]\nsite = {:?}\n", site_path.display().to_string()),
    )
    .unwrap();
    config
}

/// A site that would cut into millions of segments is refused before replay reads a sample (found from
/// outside: a route point typed 1e9 m out took replay past 17 GB, and `config check` had passed it).
#[test]
fn a_site_of_millions_of_segments_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let builtin = include_str!("../../config/site.toml");
    for (what, text) in [
        (
            "a point 1e9 m out",
            builtin.replacen("[1000.0, 500.0, 1420.0]", "[1e9, 500.0, 1420.0]", 1),
        ),
        (
            "a millimetre segment",
            builtin.replacen("segment_length_m = 50.0", "segment_length_m = 0.001", 1),
        ),
    ] {
        assert_ne!(text, builtin, "{what}");
        let config = config_naming_site(dir.path(), &text);
        for args in [
            vec!["config", "check", config.to_str().unwrap()],
            vec![
                "replay",
                "--config",
                config.to_str().unwrap(),
                "--out",
                dir.path().join("o").to_str().unwrap(),
                Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("replay-data/HT101_2019-07-01.csv")
                    .to_str()
                    .unwrap(),
            ],
        ] {
            let o = haulmon(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{what}: {args:?}");
            assert!(
                err.contains("segments of `segment_length_m`") && err.contains("at most 100000"),
                "{what}: {err}"
            );
            assert!(err.contains("site.toml"), "{what}: {err}");
        }
    }
}

/// A site whose points spread over the continent is refused even when its segment count is given (found
/// from outside on this fixes: a learned road with `segments = 61` and a point typed 1e9 m out
/// passed `config check`, and replay aborted asking for 6.7 GB for its segment index).
#[test]
fn a_site_spread_over_a_continent_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let builtin = include_str!("../../config/site.toml");
    let text = format!(
        "{builtin}\n[[roads]]\nid = \"R0001\"\nsegments = 61\npoints = [[1000.0, 500.0, 1420.0], [1.4e9, 500.0, 1420.0]]\n"
    );
    let config = config_naming_site(dir.path(), &text);
    let o = haulmon(&["config", "check", config.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "accepted");
    assert!(err.contains("spans at most 200000 m"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}

/// `haulmon ARGS` under an address-space cap of 2 GiB, so that input read without a bound aborts the
/// run (as it would run the machine out of memory) instead of taking the test machine down with it.
fn haulmon_capped(args: &[&str]) -> std::process::Output {
    use std::os::unix::process::CommandExt as _;
    let mut c = crate::common::command();
    c.args(args);
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(|| {
            let cap = libc::rlimit {
                rlim_cur: 2 << 30,
                rlim_max: 2 << 30,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &cap) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c.output().expect("run haulmon")
}

/// A side file — config, site, predictor file, previous network — is read to at most 16 MiB and refused
/// beyond it, with one line naming it (on 0bddbb9 `/dev/zero` as any of them was read until memory
/// failed: under the cap here, an abort).
#[test]
fn a_side_file_beyond_16_mib_is_refused_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let sample = sample.to_str().unwrap();
    let out = dir.path().join("o");
    let out = out.to_str().unwrap();
    let site_config = dir.path().join("site-zero.toml");
    std::fs::write(&site_config, "[segments]\nsite = \"/dev/zero\"\n").unwrap();
    let site_config = site_config.to_str().unwrap();
    let learned = dir.path().join("learned.toml");
    let learned = learned.to_str().unwrap();
    let cases: [(&[&str], &str); 7] = [
        (&["config", "check", "/dev/zero"], "config file /dev/zero"),
        (
            &["replay", "--config", "/dev/zero", "--out", out, sample],
            "config file /dev/zero",
        ),
        (
            &["replay", "--predictors", "/dev/zero", "--out", out, sample],
            "predictor file /dev/zero",
        ),
        (&["config", "check", site_config], "/dev/zero"),
        (
            &["replay", "--config", site_config, "--out", out, sample],
            "/dev/zero",
        ),
        (
            &[
                "site",
                "learn",
                "--previous",
                "/dev/zero",
                "--out",
                learned,
                sample,
            ],
            "previous network /dev/zero",
        ),
        (
            &["synth", "--site", "/dev/zero", "--out", out],
            "site file /dev/zero",
        ),
    ];
    for (args, names) in cases {
        let o = haulmon_capped(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains(names) && err.contains("16 MiB"),
            "{args:?}: {err}"
        );
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    }
}

/// The calibrations a replay builds once (the multibody rides, the FE surrogate: some 170 MB on a cold
/// cache, then cached) made before a run whose memory is measured, so that it measures the reading. The
/// measured runs keep a cache of their own, warmed once per test process before the first of them
/// (other tests building the shared cache at the same moment left it incomplete for them: CI measured
/// 176 MiB on a clean clone where a warm cache gives 15).
fn warm_calibration_cache() {
    measured_cache_home();
}

/// The XDG_CACHE_HOME of the measured runs, warmed by one replay of the sample the first time.
fn measured_cache_home() -> &'static Path {
    static HOME: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    HOME.get_or_init(|| {
        let home = Path::new(env!("CARGO_TARGET_TMPDIR")).join("measured-cache-home");
        std::fs::create_dir_all(&home).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
        let o = crate::common::command()
            .env("XDG_CACHE_HOME", &home)
            .args([
                "replay",
                "--out",
                dir.path().join("o").to_str().unwrap(),
                sample.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        home
    })
}

/// What a run of `haulmon ARGS` with `stdin` ended with: its exit status, stderr and peak resident
/// memory in MiB (from wait4, the kernel's own count for this child).
// The child is reaped by wait4 (for its rusage), which clippy does not see.
#[allow(clippy::zombie_processes)]
fn run_measured(args: &[&str], stdin: std::process::Stdio) -> (i32, String, u64) {
    use std::io::Read as _;
    let mut child = crate::common::command()
        .env("XDG_CACHE_HOME", measured_cache_home())
        .args(args)
        .stdin(stdin)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run haulmon");
    let mut stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        text
    });
    let (mut status, mut usage) = (0, unsafe { std::mem::zeroed::<libc::rusage>() });
    // SAFETY: the child is ours and not waited for elsewhere; status and usage are valid out-pointers.
    let pid = unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
    assert_eq!(pid, child.id() as i32, "wait4");
    let code = if libc::WIFEXITED(status) {
        libc::WEXITSTATUS(status)
    } else {
        128 + libc::WTERMSIG(status)
    };
    (code, reader.join().unwrap(), usage.ru_maxrss as u64 / 1024)
}

/// Endless input that is no log at all — `yes a` on stdin, /dev/urandom, a gzip of rejected rows — is
/// read in bounded memory and given up after its first 64 MiB of text with one warning naming it, exit
/// 0; for replay, `fit` and `site learn` alike (on 0bddbb9 every rejected row before the next accepted
/// one was held: `yes a | haulmon replay -` took 1.8 GB in 1.6 s and kept going).
#[test]
fn endless_rejected_rows_are_read_in_bounded_memory_and_given_up() {
    warm_calibration_cache();
    let dir = tempfile::tempdir().unwrap();
    // A gzip of a header and one bad row repeated (2.2 M rows, 150 MiB of text).
    let header = include_str!("../../replay-data/HT101_2019-07-01.csv")
        .lines()
        .next()
        .unwrap();
    let bad = "KUC,2019-07-01 06:04:44.164,HT101,168805.8,Loaded,fast,2,204.7,7456.4,7458.6,7620.3,7838.8,1000.0,500.0,1420.0\n";
    let plain = dir.path().join("bad.csv");
    {
        use std::io::Write as _;
        let mut f = std::io::BufWriter::new(std::fs::File::create(&plain).unwrap());
        writeln!(f, "{header}").unwrap();
        for _ in 0..1_400_000 {
            f.write_all(bad.as_bytes()).unwrap();
        }
    }
    let st = std::process::Command::new("gzip")
        .arg(&plain)
        .status()
        .unwrap();
    assert!(st.success());
    let gz = dir.path().join("bad.csv.gz");
    let out = dir.path().join("o");
    let (gz, out) = (gz.to_str().unwrap(), out.to_str().unwrap());
    let learned = dir.path().join("l.toml");
    let learned = learned.to_str().unwrap();
    let fitted = dir.path().join("p.toml");
    let fitted = fitted.to_str().unwrap();
    // `yes a` feeding a run's stdin; its process is ended and reaped after the run.
    let mut feeders: Vec<std::process::Child> = Vec::new();
    let mut yes = || {
        let mut y = std::process::Command::new("yes")
            .arg("a")
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let out = std::process::Stdio::from(y.stdout.take().unwrap());
        feeders.push(y);
        out
    };
    let null = std::process::Stdio::null;
    let cases: Vec<(Vec<&str>, std::process::Stdio, &str)> = vec![
        (vec!["replay", "--out", out, "-"], yes(), "-"),
        (
            vec!["replay", "--out", out, "/dev/urandom"],
            null(),
            "/dev/urandom",
        ),
        (vec!["replay", "--out", out, gz], null(), "bad.csv.gz"),
        (
            vec![
                "fit", "--model", "793C", "--state", "loaded", "--out", fitted, "-",
            ],
            yes(),
            "-",
        ),
        (vec!["site", "learn", "--out", learned, "-"], yes(), "-"),
    ];
    for (args, stdin, names) in cases {
        let (code, err, rss_mib) = run_measured(&args, stdin);
        assert!(rss_mib < 64, "{args:?}: {rss_mib} MiB\n{err}");
        let said: Vec<&str> = err.lines().filter(|l| l.contains("64 MiB")).collect();
        assert_eq!(said.len(), 1, "{args:?} (exit {code}): {err}");
        assert!(
            said[0].contains(names) && said[0].contains("not read further"),
            "{args:?}: {err}"
        );
        if args[0] == "replay" {
            assert_eq!(code, 0, "{args:?}: {err}");
        }
        // Warnings in a pipe carry no terminal colours (on 0bddbb9 they did).
        assert!(!err.contains('\u{1b}'), "{args:?}: {err:?}");
    }
    for mut y in feeders {
        let _ = y.kill();
        let _ = y.wait();
    }
}

/// A regular file of a million rejected rows ends in bounded memory; rows of a truck outside the fleet
/// are a real case and read to the end (not given up as "not a log"); rejected.csv keeps the first
/// `log.max_rejected_rows` and the rest are counted (on 0bddbb9 the file took 270 MB, linearly, and a
/// gzip of one row repeated wrote an 8 GB rejected.csv).
#[test]
fn a_million_rejected_rows_end_in_bounded_memory_and_the_kept_ones_are_capped() {
    warm_calibration_cache();
    let dir = tempfile::tempdir().unwrap();
    let sample = include_str!("../../replay-data/HT101_2019-07-01.csv");
    let mut lines = sample.lines();
    let header = lines.next().unwrap();
    let row = lines.next().unwrap().replace("HT101", "HT999");
    let log = dir.path().join("HT999.csv");
    const ROWS: u64 = 1_000_100;
    {
        use std::io::Write as _;
        let mut f = std::io::BufWriter::new(std::fs::File::create(&log).unwrap());
        writeln!(f, "{header}").unwrap();
        for _ in 0..ROWS {
            writeln!(f, "{row}").unwrap();
        }
    }
    let out = dir.path().join("o");
    let (code, err, rss_mib) = run_measured(
        &[
            "replay",
            "--out",
            out.to_str().unwrap(),
            log.to_str().unwrap(),
        ],
        std::process::Stdio::null(),
    );
    assert_eq!(code, 0, "{err}");
    assert!(rss_mib < 64, "{rss_mib} MiB");
    assert!(!err.contains("not read further"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let rows = &summary["rows"];
    assert_eq!(rows["rejected"], ROWS, "{rows}");
    assert_eq!(
        rows["rejected_by_reason"]["unknown_equipment"], ROWS,
        "{rows}"
    );
    assert_eq!(rows["rejected_not_kept"], ROWS - 1_000_000, "{rows}");
    let kept = std::io::BufRead::lines(std::io::BufReader::new(
        std::fs::File::open(out.join("rejected.csv")).unwrap(),
    ))
    .count();
    assert_eq!(kept as u64, 1 + 1_000_000);
}

/// Outputs written whole (`site learn --out`, `--geojson`, replay's summary and segment files) write
/// through a symlink to what it names and to a device or FIFO as they are, or refuse: never a regular
/// file left where a device, FIFO or link was (on 0bddbb9, run as root, `site learn --out /dev/full`
/// replaced the device with a file and exited 0, and a symlink was replaced by a file).
#[test]
fn whole_file_outputs_write_through_links_and_devices_or_refuse() {
    use std::os::unix::fs::FileTypeExt as _;
    let dir = tempfile::tempdir().unwrap();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let sample = sample.to_str().unwrap();
    let at = |name: &str| dir.path().join(name);
    let kind = |name: &str| std::fs::symlink_metadata(at(name)).unwrap().file_type();
    // A link to a file not there yet: the file is written, the link stays.
    std::os::unix::fs::symlink("learned.toml", at("link.toml")).unwrap();
    let fifo = std::ffi::CString::new(at("fifo.geojson").to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(fifo.as_ptr(), 0o644) }, 0);
    let link = at("link.toml");
    let o = haulmon(&["site", "learn", "--out", link.to_str().unwrap(), sample]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(kind("link.toml").is_symlink());
    assert!(std::fs::read_to_string(at("learned.toml"))
        .unwrap()
        .contains("[[roads]]"));
    // A FIFO nobody reads: refused, and still a FIFO.
    let out = at("o.toml");
    let o = haulmon(&[
        "site",
        "learn",
        "--out",
        out.to_str().unwrap(),
        "--geojson",
        at("fifo.geojson").to_str().unwrap(),
        sample,
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("fifo.geojson"));
    assert!(kind("fifo.geojson").is_fifo());
    // Devices (made here, as root can): a full one refuses with its error, a null one takes it (`--fresh`:
    // an existing `--out` is otherwise read as the previous network).
    if unsafe { libc::geteuid() } == 0 {
        for (name, minor) in [("full", 7), ("null", 3)] {
            let c = std::ffi::CString::new(at(name).to_str().unwrap()).unwrap();
            let dev = libc::makedev(1, minor);
            assert_eq!(
                unsafe { libc::mknod(c.as_ptr(), libc::S_IFCHR | 0o666, dev) },
                0
            );
        }
        let o = haulmon(&[
            "site",
            "learn",
            "--fresh",
            "--out",
            at("full").to_str().unwrap(),
            sample,
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("No space left on device"),
            "{err}"
        );
        let o = haulmon(&[
            "site",
            "learn",
            "--fresh",
            "--out",
            at("null").to_str().unwrap(),
            sample,
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(kind("full").is_char_device() && kind("null").is_char_device());
    }
}

/// An output that is one of the command's inputs, or two outputs that are one file, is refused with one
/// line before anything is written (found from outside: on a9ffb81 `replay --out DIR DIR/alerts.jsonl`
/// truncated its own log and summed up an empty one; `fit --out LOG` replaced the log with the
/// predictor; `site learn --out X --geojson X` left only the GeoJSON; `simulate --series F --profile F`
/// kept only the series).
#[test]
fn an_output_that_is_an_input_or_another_output_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let at = |name: &str| dir.path().join(name);
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let original = std::fs::read(&sample).unwrap();
    // The log sits where the replay writes alerts.jsonl; another is reached through a link.
    std::fs::create_dir(at("out")).unwrap();
    std::fs::write(at("out/alerts.jsonl"), &original).unwrap();
    std::fs::write(at("log.csv"), &original).unwrap();
    std::os::unix::fs::symlink(at("log.csv"), at("out/summary.json")).unwrap();
    let s = |p: std::path::PathBuf| p.to_str().unwrap().to_string();
    let refused = |args: &[String], words: &[&str]| {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = haulmon(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        for w in words {
            assert!(err.contains(w), "{args:?}: {w:?} not in {err}");
        }
    };
    let out = s(at("out"));
    refused(
        &[
            "replay".into(),
            "--out".into(),
            out.clone(),
            s(at("out/alerts.jsonl")),
        ],
        &["the log", "alerts.jsonl", "same file"],
    );
    refused(
        &[
            "replay".into(),
            "--out".into(),
            out.clone(),
            s(at("log.csv")),
        ],
        &["summary.json", "same file"],
    );
    refused(
        &[
            "fit".into(),
            "--model".into(),
            "793F".into(),
            "--state".into(),
            "loaded".into(),
            "--out".into(),
            s(at("out/summary.json")),
            s(at("log.csv")),
        ],
        &["--out", "same file"],
    );
    for (net, geojson) in [("n.toml", "./n.toml"), ("n.grid.geojson", "n.geojson")] {
        refused(
            &[
                "site".into(),
                "learn".into(),
                "--out".into(),
                s(at(net)),
                "--geojson".into(),
                s(at(geojson)),
                s(at("log.csv")),
            ],
            &["--out", "--geojson", "same file"],
        );
    }
    refused(
        &[
            "site".into(),
            "learn".into(),
            "--out".into(),
            s(at("n.toml")),
            "--geojson".into(),
            s(at("log.csv")),
            s(at("log.csv")),
        ],
        &["the log", "--geojson"],
    );
    refused(
        &[
            "simulate".into(),
            "--length-m".into(),
            "50".into(),
            "--series".into(),
            s(at("s.csv")),
            "--profile".into(),
            s(at("./s.csv")),
        ],
        &["--profile", "--series"],
    );
    refused(
        &[
            "replay".into(),
            "--out".into(),
            s(at("o2")),
            "--orders".into(),
            s(at("o2/summary.json")),
            s(at("log.csv")),
        ],
        &["--orders", "summary.json", "same file"],
    );
    refused(
        &[
            "replay".into(),
            "--out".into(),
            s(at("o2")),
            "--orders".into(),
            s(at("log.csv")),
            s(at("log.csv")),
        ],
        &["--orders", "the log"],
    );
    // Nothing was written: the logs are whole and no output was made.
    assert_eq!(std::fs::read(at("out/alerts.jsonl")).unwrap(), original);
    assert_eq!(std::fs::read(at("log.csv")).unwrap(), original);
    for made in [
        "n.toml",
        "n.geojson",
        "n.grid.geojson",
        "s.csv",
        "out/rejected.csv",
    ] {
        assert!(!at(made).exists(), "{made} was written");
    }
}

/// The third outside attack on the fixes above: an output over a side file (the config, its site file,
/// a predictor file), over standard input when it is a file, over a generator's input, or over another
/// output through a link (also one to nothing yet). Each exited 0 having replaced the file, on ea05ace.
#[test]
fn an_output_over_a_side_file_stdin_or_another_output_through_a_link_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let at = |name: &str| dir.path().join(name);
    let s = |name: &str| at(name).to_str().unwrap().to_string();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let log = sample.to_str().unwrap().to_string();
    let original = std::fs::read(&sample).unwrap();
    std::fs::write(at("stdin.csv"), &original).unwrap();
    std::fs::write(at("c.toml"), "").unwrap();
    std::fs::write(at("p.toml"), "predictors = []\n").unwrap();
    let site = include_str!("../../config/site.toml");
    std::fs::write(at("site.toml"), site).unwrap();
    std::fs::write(
        at("c-site.toml"),
        format!("[segments]\nsite = {:?}\n", s("site.toml")),
    )
    .unwrap();
    for d in ["o", "links", "gen"] {
        std::fs::create_dir(at(d)).unwrap();
    }
    std::fs::write(at("o/summary.json"), "").unwrap();
    std::os::unix::fs::symlink("segments.json", at("links/summary.json")).unwrap();
    std::fs::write(at("gen/c.toml"), "").unwrap();
    std::os::unix::fs::symlink("x.csv", at("xl.csv")).unwrap();
    let run = |args: &[String], stdin: Option<&Path>, words: &[&str]| {
        let mut c = crate::common::command();
        c.args(args);
        if let Some(f) = stdin {
            c.stdin(std::fs::File::open(f).unwrap());
        }
        let o = c.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        for w in words {
            assert!(err.contains(w), "{args:?}: {w:?} not in {err}");
        }
    };
    let fit = |out: &str, extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = ["fit", "--model", "793B", "--state", "loaded", "--out", out]
            .iter()
            .map(|x| x.to_string())
            .collect();
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let v = |a: &[&str]| -> Vec<String> { a.iter().map(|x| x.to_string()).collect() };
    run(
        &fit("/dev/stdin", &["-"]),
        Some(&at("stdin.csv")),
        &["the log -", "--out"],
    );
    run(
        &fit(&s("c.toml"), &["--config", &s("c.toml"), &log]),
        None,
        &["--config"],
    );
    run(
        &v(&[
            "site",
            "learn",
            "-",
            "--out",
            &s("n.toml"),
            "--geojson",
            "/proc/self/fd/0",
        ]),
        Some(&at("stdin.csv")),
        &["the log -", "--geojson"],
    );
    run(
        &v(&[
            "site",
            "learn",
            "--fresh",
            "--out",
            &s("c.toml"),
            "--config",
            &s("c.toml"),
            &log,
        ]),
        None,
        &["--config", "--out"],
    );
    run(
        &v(&[
            "simulate",
            "--length-m",
            "50",
            "--series",
            &s("site.toml"),
            "--config",
            &s("c-site.toml"),
        ]),
        None,
        &["segments.site", "--series"],
    );
    run(
        &v(&[
            "road",
            "--method",
            "fe-elastic",
            "--mesh",
            "coarse",
            "--vtu",
            &s("c.toml"),
            "--config",
            &s("c.toml"),
        ]),
        None,
        &["--config", "--vtu"],
    );
    run(
        &v(&[
            "replay",
            &log,
            "--out",
            &s("o"),
            "--config",
            &s("o/summary.json"),
        ]),
        None,
        &["--config", "summary.json"],
    );
    run(
        &v(&[
            "replay",
            &log,
            "--out",
            &s("o"),
            "--predictors",
            &s("o/summary.json"),
        ]),
        None,
        &["--predictors", "summary.json"],
    );
    run(
        &v(&["replay", &log, "--out", &s("links")]),
        None,
        &["summary.json", "segments.json", "same file"],
    );
    run(
        &v(&[
            "simulate",
            "--length-m",
            "50",
            "--series",
            &s("x.csv"),
            "--profile",
            &s("xl.csv"),
        ]),
        None,
        &["--profile", "--series"],
    );
    run(
        &v(&[
            "gen-log",
            "--days",
            "1",
            "--hours",
            "0.1",
            "--out",
            &s("gen"),
            "--config",
            &s("gen/c.toml"),
        ]),
        None,
        &["--config", "output folder"],
    );
    run(
        &v(&[
            "synth",
            "--days",
            "1",
            "--out",
            &s("gen"),
            "--site",
            &s("gen/c.toml"),
        ]),
        None,
        &["--site", "output folder"],
    );
    assert_eq!(std::fs::read(at("stdin.csv")).unwrap(), original);
    assert_eq!(std::fs::read_to_string(at("c.toml")).unwrap(), "");
    assert_eq!(std::fs::read_to_string(at("site.toml")).unwrap(), site);
    assert_eq!(std::fs::read_to_string(at("o/summary.json")).unwrap(), "");
    for made in ["x.csv", "n.toml", "links/segments.json", "o/alerts.jsonl"] {
        assert!(!at(made).exists(), "{made} was written");
    }
    assert_eq!(std::fs::read_dir(at("gen")).unwrap().count(), 1);
}

/// The fourth outside attack on these fixes: inputs named as the files a command makes beside its
/// outputs — SQLite's `DB-journal`, the `NAME.tmp` a whole file is written through, the calibration
/// cache's entries — or reached from a generator's folder by a hard link; each was destroyed with exit 0
/// on 7b482e1. A temporary that is a link to another file is replaced, not written through; two outputs
/// to /dev/null are no clash.
#[test]
fn inputs_named_as_side_outputs_or_linked_into_a_folder_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let at = |name: &str| dir.path().join(name);
    let s = |name: &str| at(name).to_str().unwrap().to_string();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let original = std::fs::read(&sample).unwrap();
    for name in [
        "db-journal",
        "ou/summary.json.tmp",
        "net.toml.tmp",
        "cc/entry.bin",
        "a.csv",
    ] {
        if let Some(parent) = at(name).parent() {
            std::fs::create_dir_all(parent).unwrap();
        }
        std::fs::write(at(name), &original).unwrap();
    }
    std::fs::write(at("cfg.toml"), "site_id = \"KUC\"\n").unwrap();
    std::fs::create_dir(at("gl")).unwrap();
    std::fs::hard_link(at("cfg.toml"), at("gl/HT101_2019-07-01.csv")).unwrap();
    std::fs::write(
        at("cal.toml"),
        format!("[calibration_cache]\ndir = {:?}\n", s("cc")),
    )
    .unwrap();
    let v = |a: &[&str]| -> Vec<String> { a.iter().map(|x| x.to_string()).collect() };
    for (args, words) in [
        (
            v(&[
                "replay",
                &s("db-journal"),
                "--orders",
                &s("db"),
                "--out",
                &s("o1"),
            ]),
            vec!["the log", "db-journal"],
        ),
        (
            v(&["replay", &s("ou/summary.json.tmp"), "--out", &s("ou")]),
            vec!["the log", "temporary file"],
        ),
        (
            v(&["site", "learn", &s("net.toml.tmp"), "--out", &s("net.toml")]),
            vec!["the log", "temporary file"],
        ),
        (
            v(&[
                "replay",
                &s("cc/entry.bin"),
                "--config",
                &s("cal.toml"),
                "--out",
                &s("o2"),
            ]),
            vec!["the log", "cc"],
        ),
        (
            v(&[
                "gen-log",
                "--days",
                "1",
                "--hours",
                "0.1",
                "--out",
                &s("gl"),
                "--config",
                &s("cfg.toml"),
            ]),
            vec!["--config", "output folder"],
        ),
    ] {
        let o = haulmon(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        for w in words {
            assert!(err.contains(w), "{args:?}: {w:?} not in {err}");
        }
    }
    for name in [
        "db-journal",
        "ou/summary.json.tmp",
        "net.toml.tmp",
        "cc/entry.bin",
    ] {
        assert_eq!(std::fs::read(at(name)).unwrap(), original, "{name}");
    }
    assert_eq!(
        std::fs::read_to_string(at("cfg.toml")).unwrap(),
        "site_id = \"KUC\"\n"
    );
    // A temporary name linked to another file: the link is replaced, the file it named kept.
    std::fs::create_dir(at("ou2")).unwrap();
    std::os::unix::fs::symlink(at("a.csv"), at("ou2/segments.json.tmp")).unwrap();
    let o = haulmon(&["replay", sample.to_str().unwrap(), "--out", &s("ou2")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(at("a.csv")).unwrap(), original);
    assert!(at("ou2/segments.json").is_file());
    // Two outputs to /dev/null write through it, replacing nothing.
    let o = haulmon(&[
        "simulate",
        "--length-m",
        "10",
        "--series",
        "/dev/null",
        "--profile",
        "/dev/null",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A predictor file's errors name it as one (they said "config"), a type error quoting 1e300 for a
/// count stays short (serde wrote all 301 digits), gen-log's folder errors name the folder. Found from
/// outside on this fixes.
#[test]
fn errors_name_the_predictor_file_and_the_folder_and_quote_a_huge_count_short() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("p1.toml");
    std::fs::write(&p, "x = 1\n").unwrap();
    let out = dir.path().join("o");
    let log = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let o = haulmon(&[
        "replay",
        "--predictors",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        log.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.starts_with("haulmon: predictor file ") && err.contains("p1.toml"),
        "{err}"
    );
    let c = dir.path().join("c.toml");
    std::fs::write(&c, "[thresholds]\nbaseline_warmup_samples = 1e300\n").unwrap();
    let o = haulmon(&["config", "check", c.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.len() < 400 && err.contains("1e300"), "{err}");
    // gen-log's folder errors name the folder (they said "No such file or directory" alone).
    let o = haulmon(&[
        "gen-log",
        "--days",
        "1",
        "--hours",
        "0.1",
        "--out",
        "/proc/none/x",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("/proc/none/x"), "{err}");
}

/// A file named twice — `LOG LOG`, a folder and a file in it, `- /dev/stdin` with the file as standard
/// input — is refused as a stream is (found from outside on this fixes: each copy's rows were
/// read again, every one a `duplicate_row`).
#[test]
fn a_file_given_twice_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let folder = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data");
    let sample = folder.join("HT101_2019-07-01.csv");
    let out = dir.path().join("o");
    let (out, log) = (out.to_str().unwrap(), sample.to_str().unwrap());
    for (args, stdin) in [
        (vec!["replay", "--out", out, log, log], None),
        (
            vec!["replay", "--out", out, folder.to_str().unwrap(), log],
            None,
        ),
        (
            vec!["replay", "--out", out, "-", "/dev/stdin"],
            Some(&sample),
        ),
    ] {
        let stdin = match stdin {
            Some(f) => std::process::Stdio::from(std::fs::File::open(f).unwrap()),
            None => std::process::Stdio::null(),
        };
        let (code, err, _) = run_measured(&args, stdin);
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(
            err.contains("same file") && err.trim_end().lines().count() == 1,
            "{args:?}: {err}"
        );
    }
    assert!(!Path::new(out).exists());
}

/// The same stream named twice — `- -`, or a FIFO and a link to it — is refused with one line before a
/// row is read (on 0bddbb9 two readers split it: of 5,264 rows 593 were accepted, 4,671 discarded as
/// "not a log", one row cut in two).
#[test]
fn the_same_stream_given_twice_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let out = dir.path().join("o");
    let out = out.to_str().unwrap();
    let stdin = std::process::Stdio::from(std::fs::File::open(&sample).unwrap());
    let (code, err, _) = run_measured(&["replay", "--out", out, "-", "-"], stdin);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("same stream") && err.trim_end().lines().count() == 1,
        "{err}"
    );
    let fifo = dir.path().join("feed.fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    let link = dir.path().join("also.fifo");
    std::os::unix::fs::symlink(&fifo, &link).unwrap();
    let (fifo, link) = (fifo.to_str().unwrap(), link.to_str().unwrap());
    let (code, err, _) = run_measured(
        &["replay", "--out", out, fifo, link],
        std::process::Stdio::null(),
    );
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("same stream") && err.contains("also.fifo"),
        "{err}"
    );
}

/// Every error is one line: a command line clap refuses (its own text is a paragraph with a tip, the
/// usage and a pointer to --help), and a path holding a line break or a terminal escape, which is shown
/// escaped (on 0bddbb9 both took several lines, the escape raw).
#[test]
fn errors_are_one_line_with_control_characters_escaped() {
    let cases: [(&[&str], i32, &str); 5] = [
        (&["replay", "--bogus"], 2, "'--bogus'"),
        (&["replay"], 2, "<LOGS>"),
        (&["simulate", "--speed-kmh", "fast"], 2, "'fast'"),
        (
            &["replay", "--config", "/nowhere/a\nb", "x.csv"],
            1,
            "/nowhere/a\\nb",
        ),
        (
            &[
                "replay",
                "--out",
                "/nowhere/o",
                "/nowhere/\u{1b}[31mred.csv",
            ],
            1,
            "\\u{1b}[31mred.csv",
        ),
    ];
    for (args, code, names) in cases {
        let o = haulmon(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(
            err.starts_with("haulmon: ") && err.contains(names),
            "{args:?}: {err}"
        );
        assert!(!err.contains('\u{1b}'), "{args:?}: {err:?}");
    }
}

/// A header that names a column the config maps twice is refused naming both fields (an unmapped
/// repeat stays allowed); NUL bytes that are not UTF-16's pattern are called binary, not UTF-16 (on
/// 0bddbb9 the first `lf_strut` silently won, and a lone NUL or a gzip of zeros "was UTF-16").
#[test]
fn a_mapped_column_named_twice_is_refused_and_binary_is_not_called_utf16() {
    let dir = tempfile::tempdir().unwrap();
    let sample = include_str!("../../replay-data/HT101_2019-07-01.csv");
    let (header, rows) = sample.split_once('\n').unwrap();
    let rows: String = rows
        .lines()
        .take(20)
        .map(|l| format!("{l},7000.0,x\n"))
        .collect();
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        p.to_str().unwrap().to_string()
    };
    let twice = write(
        "twice.csv",
        format!("{header},lf_strut,comment\n{rows}").as_bytes(),
    );
    let extra = write(
        "extra.csv",
        format!("{header},comment2,comment2\n{rows}").as_bytes(),
    );
    let nul = write("nul.csv", b"\0\n");
    let zeros = write("zeros.csv", &[0u8; 4096]);
    let out = dir.path().join("o");
    let o = haulmon(&[
        "replay",
        "--json",
        "--out",
        out.to_str().unwrap(),
        &twice,
        &extra,
        &nul,
        &zeros,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let unusable = summary["unusable_files"].as_array().unwrap();
    let reason = |file: &str| {
        unusable
            .iter()
            .find(|u| u["file"].as_str().unwrap().ends_with(file))
            .map(|u| u["reason"].as_str().unwrap().to_string())
    };
    let r = reason("twice.csv").expect("twice.csv refused");
    assert!(
        r.contains("`lf_strut` twice") && r.contains("fields 9 and 16"),
        "{r}"
    );
    assert_eq!(
        reason("extra.csv"),
        None,
        "an unmapped repeat is allowed: {unusable:?}"
    );
    for f in ["nul.csv", "zeros.csv"] {
        let r = reason(f).unwrap_or_else(|| panic!("{f} refused: {unusable:?}"));
        assert!(r.contains("binary") && !r.contains("UTF-16"), "{f}: {r}");
    }
    assert_eq!(summary["rows"]["accepted"], 20, "extra.csv's rows taken");
}

/// `config check` refuses, naming the key, the values that made replay panic or abort on 0bddbb9 (a
/// sweep of every numeric key at 0, -1, 1e-300, 1e300, NaN, inf and 5e-324, replaying what it accepted:
/// these were accepted and then panicked, aborted or ran out of memory).
#[test]
fn config_check_refuses_what_replay_could_not_run() {
    let dir = tempfile::tempdir().unwrap();
    let layers = |n: usize, thick: f64| {
        let layer = format!(
            "{{ name = \"L\", thickness_m = {thick}, e_mpa = 150.0, poisson = 0.3, density_kg_m3 = 1800.0, \
             cohesion_kpa = 40.0, friction_deg = 45.0, dilation_deg = 20.0 }}"
        );
        format!(
            "[road_sections.seed]\nlayers = [{}]\n",
            vec![layer; n].join(", ")
        )
    };
    let fleet: String = (0..5001).map(|i| format!("T{i} = \"793B\"\n")).collect();
    let mut cases: Vec<(String, String)> = Vec::new();
    for (field, v) in [
        ("front_strut_c_ns_per_m", "1e300"),
        ("wheelbase_m", "1e19"),
        ("wheelbase_m", "5e-324"),
        ("front_strut_k_n_per_m", "1e-300"),
        ("tire_inflation_kpa", "1e300"),
        ("tire_kg", "1e300"),
        ("front_track_m", "1e300"),
        ("rear_elements_per_side", "1000000000"),
        // Found from outside on this fixes: accepted, against the documented ranges.
        ("front_axle_kg", "0"),
        ("rear_axle_kg", "0"),
    ] {
        for model in ["793B", "797F"] {
            cases.push((
                format!("[dynamics.{model}]\n{field} = {v}\n"),
                format!("dynamics.{model}.{field}"),
            ));
        }
    }
    // Found from outside on this fixes: each passed, and a front share of 5e-324 gave a front
    // DFC of -1.8e308; the validation limits at 1e-300 rejected every row of a log.
    for (key, v) in [
        ("truck_models.797F.front_share", "5e-324"),
        ("validation.max_forward_jump_s", "1e-300"),
        ("validation.max_speed_kmh", "1e-300"),
        ("validation.max_strut_kpa", "5e-324"),
        ("validation.max_payload_factor", "1e-300"),
        ("validation.max_grid_coordinate_m", "1e-300"),
        ("validation.max_service_hours", "1e-300"),
    ] {
        let (table, field) = key.rsplit_once('.').unwrap();
        cases.push((format!("[{table}]\n{field} = {v}\n"), key.to_string()));
    }
    for (text, key) in [
        (
            "[truck_models.793B]\nmax_static_tire_load_kn = 1e300\n".to_string(),
            "truck_models.793B.max_static_tire_load_kn",
        ),
        (
            "[truck_models.793B]\nmax_static_tire_load_kn = 1e-300\n".to_string(),
            "truck_models.793B.max_static_tire_load_kn",
        ),
        (
            "[truck_models.793B]\ngmw_t = 5e-324\n".to_string(),
            "truck_models.793B.gmw_t",
        ),
        (
            "[segments]\nwindow_h = 1e-300\n".to_string(),
            "segments.window_h",
        ),
        (
            "[segments]\ndual_spacing_tire_widths = 1e300\n".to_string(),
            "segments.dual_spacing_tire_widths",
        ),
        (
            "[validation]\nlatest_year = 0\n".to_string(),
            "validation.latest_year",
        ),
        (layers(80, 0.1), "road_sections.seed.layers"),
        (layers(4, 1e6), "road_sections.seed.layers"),
        // Dilation above friction: the FE road refuses it, so the section lost its surrogate.
        (
            layers(4, 1.0).replace("dilation_deg = 20.0", "dilation_deg = 50.0"),
            "road_sections.seed.layers[0]",
        ),
        (format!("[fleet]\n{fleet}"), "fleet"),
        // From the outside attack on this first fixes: 30 FE loads ran past a minute, and a
        // record limit of 2^30 aborted on a 700 MB line.
        (
            format!(
                "[segments]\nfe_surrogate_loads_kn = [{}]\n",
                (1..=30)
                    .map(|k| format!("{}.0", 100 * k))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            "segments.fe_surrogate_loads_kn",
        ),
        (
            "[log]\nmax_record_bytes = 1073741824\n".to_string(),
            "log.max_record_bytes",
        ),
        // Two files of a 64 MiB line each aborted within 2 GB (the outside attack on the second fixes).
        (
            "[log]\nmax_record_bytes = 67108864\n".to_string(),
            "log.max_record_bytes",
        ),
        (
            "[segments]\nmax_distance_m = 1e308\n".to_string(),
            "segments.max_distance_m",
        ),
        ("[roads]\nblur_m = 1e20\n".to_string(), "roads.blur_m"),
        // The second outside attack on this fixes: 1e-9 days divided by zero in replay's
        // learning; 1,000 m of smoothing on 1.35 m cells took 59 s; 1e-300 traversals made every
        // touched cell road (site learn 100 s).
        (
            "[segments]\nsite = \"learn\"\n[roads]\nrelearn_days = 1e-9\n".to_string(),
            "roads.relearn_days",
        ),
        (
            "[roads]\nblur_m = 1000.0\ncell_m = 1.35\n".to_string(),
            "roads.blur_m",
        ),
        (
            "[roads]\nmin_traversals = 1e-300\n".to_string(),
            "roads.min_traversals",
        ),
        (
            "[roads]\nhalf_width_m = 1.7976931348623157e308\n".to_string(),
            "roads.half_width_m",
        ),
        // Taken as they were, and then no work order opened (NaN) or no grading was ever judged.
        (
            "[segments]\nwork_order_priority = nan\n".to_string(),
            "segments.work_order_priority",
        ),
        (
            "[segments]\nverify_fraction = -1.0\n".to_string(),
            "segments.verify_fraction",
        ),
        (
            "[segments]\nverify_fraction = inf\n".to_string(),
            "segments.verify_fraction",
        ),
        (
            "[segments]\nverify_passes = 0\n".to_string(),
            "segments.verify_passes",
        ),
    ] {
        cases.push((text, key.to_string()));
    }
    for (text, key) in cases {
        let path = dir.path().join("c.toml");
        std::fs::write(&path, &text).unwrap();
        let o = haulmon(&["config", "check", path.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success(),
            "accepted: {}",
            &text[..text.len().min(200)]
        );
        assert!(err.contains(&format!("key `{key}`")), "{key}: {err}");
    }
}

/// Every numeric option of `simulate`, `road`, `synth` and `gen-log` at values a model cannot take is
/// refused with one line — never a panic (101) or an abort (134): on 0bddbb9 these panicked or aborted
/// (`simulate --length-m 1e9`, `--dt 1e-12`, `--harmonics 1e9`, `--speed-kmh 1e-300`, quarter-car
/// `--suspension-c 1e300`, `--cg-left-m nan`; `road` at 1e300 loads or a 1e6 m block; `synth --days`
/// and `gen-log --days` of any size wrote gigabytes).
#[test]
fn numeric_options_out_of_range_are_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let out = out.to_str().unwrap();
    // A sweep of 51 values (each a whole run): refused, as 5,000 ran for good.
    let values: Vec<String> = (0..51).map(|k| (100 + k).to_string()).collect();
    let sweep = format!("wearing-e={}", values.join(","));
    let sweep_payload = values.join(",");
    let confining = values.join(",");
    let fe_sweep = format!("payload={}", values[..11].join(","));
    let cases: Vec<Vec<&str>> = vec![
        vec!["simulate", "--length-m", "1e9"],
        vec!["simulate", "--length-m", "1e308"],
        vec!["simulate", "--dt", "1e-12"],
        vec!["simulate", "--harmonics", "1000000000"],
        vec!["simulate", "--speed-kmh", "1e-300"],
        vec![
            "simulate",
            "--length-m",
            "10000",
            "--speed-kmh",
            "1",
            "--dt",
            "1e-5",
        ],
        vec![
            "simulate",
            "--model",
            "quarter-car",
            "--suspension-c",
            "1e300",
        ],
        vec!["simulate", "--cg-left-m", "nan"],
        vec!["simulate", "--payload-pct", "inf"],
        vec!["road", "--load-kn", "1e300"],
        vec!["road", "--dfc", "1e308"],
        vec!["road", "--dual-spacing-m", "1e300"],
        vec!["road", "--inflation-kpa", "1e-300"],
        vec!["road", "--method", "fe-elastic", "--length-m", "1e6"],
        vec!["road", "--method", "fe-elastic", "--layers", "1e6:150:0.3"],
        vec![
            "road",
            "--method",
            "fe-elastic",
            "--length-m",
            "500",
            "--width-m",
            "500",
            "--mesh",
            "uniform",
        ],
        vec![
            "road",
            "--method",
            "fe-elastic",
            "--mesh",
            "uniform",
            "--length-m",
            "120",
            "--width-m",
            "120",
        ],
        vec!["road", "--sweep", &sweep],
        // 50 fine-mesh Mohr-Coulomb solves took 84 s (found from outside on this fixes).
        vec!["road", "--method", "fe-mc", "--sweep", &fe_sweep],
        vec!["simulate", "--sweep-payload", &sweep_payload],
        // Products of options each in range (found from outside on this fixes): 65 s, 112 s
        // and more than 120 s.
        vec!["simulate", "--length-m", "10000", "--harmonics", "100000"],
        vec![
            "simulate",
            "--model",
            "full",
            "--length-m",
            "10000",
            "--speed-kmh",
            "3.6",
            "--dt",
            "0.001",
            "--sweep-payload",
            "0,10,20,30,40,50,60,70,80,90,100,110,120,130,140,150,160,170,180,190,200",
        ],
        vec![
            "road",
            "--method",
            "fe-mc",
            "--mesh",
            "uniform",
            "--length-m",
            "395",
        ],
        vec!["synth", "--days", "100000", "--out", out],
        vec!["gen-log", "--days", "100000", "--out", out],
        // 1e300 ran and printed 300-digit stresses; 2,000 values took 14 s (10,000 would take 70).
        vec!["road", "--method", "triaxial", "--confining-kpa", "1e300"],
        vec![
            "road",
            "--method",
            "triaxial",
            "--confining-kpa",
            &confining,
        ],
        // Wrote the 15 trucks of the fleet, silently (found from outside on this fixes).
        vec!["gen-log", "--trucks", "1000000", "--out", out],
        vec!["gen-log", "--trucks", "0", "--out", out],
        // One truck's files written over and over, and counted each time.
        vec!["gen-log", "--ids", "HT101,HT102,HT101", "--out", out],
        vec!["synth", "--ids", "HT101,HT101", "--days", "1", "--out", out],
        vec!["gen-log", "--ids", ",", "--out", out],
    ];
    for args in cases {
        let o = haulmon(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        let code = o.status.code();
        assert!(
            matches!(code, Some(1) | Some(2)),
            "{args:?}: {code:?} {err}"
        );
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// A gzip with garbage after its last member, or cut short, gives its rows up to the damage and one
/// rejected `damaged_compression` row naming it; the run goes on with the other files (on 0bddbb9 it
/// failed the whole replay with "unexpected end of file").
#[test]
fn a_damaged_gzip_gives_its_rows_and_one_rejected_row() {
    let dir = tempfile::tempdir().unwrap();
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let plain = dir.path().join("HT101.csv");
    std::fs::copy(&sample, &plain).unwrap();
    assert!(std::process::Command::new("gzip")
        .arg("-k")
        .arg(&plain)
        .status()
        .unwrap()
        .success());
    let gz = std::fs::read(dir.path().join("HT101.csv.gz")).unwrap();
    let rows = std::fs::read_to_string(&sample).unwrap().lines().count() as u64 - 1;
    let mut trailing = gz.clone();
    trailing.extend_from_slice(b"\x1f\x8bgarbage after the last member");
    let cut = gz[..gz.len() / 2].to_vec();
    let other = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT201_2019-07-01.csv");
    let other_rows = std::fs::read_to_string(&other).unwrap().lines().count() as u64 - 1;
    for (name, bytes, whole) in [
        ("trailing.csv.gz", trailing, true),
        ("cut.csv.gz", cut, false),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        let out = dir.path().join(format!("o-{name}"));
        let o = haulmon(&[
            "replay",
            "--json",
            "--out",
            out.to_str().unwrap(),
            path.to_str().unwrap(),
            other.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let r = &summary["rows"];
        assert_eq!(
            r["rejected_by_reason"]["damaged_compression"], 1,
            "{name}: {r}"
        );
        let accepted = r["accepted"].as_u64().unwrap();
        if whole {
            assert_eq!(accepted, rows + other_rows, "{name}: {r}");
        } else {
            assert!(
                accepted > other_rows && accepted < rows + other_rows,
                "{name}: {r}"
            );
        }
        let kept = std::fs::read_to_string(out.join("rejected.csv")).unwrap();
        assert!(
            kept.lines()
                .any(|l| l.contains(name) && l.contains("damaged_compression")),
            "{kept}"
        );
    }
}

/// A warning that quotes a file's name is one line too when the name holds a line break.
#[test]
fn a_warning_naming_a_file_with_a_line_break_is_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let odd = dir.path().join("two\nlines.csv");
    std::fs::write(&odd, "not a log\n").unwrap();
    let out = dir.path().join("o");
    let o = haulmon(&[
        "replay",
        "--out",
        out.to_str().unwrap(),
        odd.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let warnings: Vec<&str> = err.lines().filter(|l| l.contains("warning")).collect();
    assert_eq!(warnings.len(), 1, "{err}");
    assert!(
        warnings[0].contains("two\\nlines.csv") && warnings[0].ends_with("rejected.csv"),
        "{err}"
    );
}

/// A FIFO in place of a file written whole gets all of it at its reader's pace (the write blocks once
/// the FIFO is open; non-blocking, it stopped at the pipe's 64 KiB and cut segments.json short — the
/// outside attack on this first fixes), and stays a FIFO; one nobody reads is refused saying so.
#[test]
fn a_fifo_read_while_written_gets_the_whole_file() {
    use std::os::unix::fs::FileTypeExt as _;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    std::fs::create_dir(&out).unwrap();
    let fifo = out.join("segments.json");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    let reading = fifo.clone();
    // Opening to read waits for the writer; then it reads to the writer's close.
    let reader = std::thread::spawn(move || std::fs::read_to_string(reading).unwrap());
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let o = haulmon(&[
        "replay",
        "--out",
        out.to_str().unwrap(),
        sample.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = reader.join().unwrap();
    assert!(text.len() > 65_536, "{} bytes", text.len());
    serde_json::from_str::<serde_json::Value>(&text).expect("the whole segments.json");
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());
    assert!(out.join("summary.json").is_file());
    // Nobody reading now: refused, in words.
    let o = haulmon(&[
        "replay",
        "--out",
        out.to_str().unwrap(),
        sample.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("a FIFO that nobody reads"),
        "{err}"
    );
    // `site learn --out FIFO` without --fresh took the FIFO for the previous network and blocked
    // reading it (found from outside on this fixes): a FIFO is where the network goes.
    let reading = fifo.clone();
    let reader = std::thread::spawn(move || std::fs::read_to_string(reading).unwrap());
    let o = haulmon(&[
        "site",
        "learn",
        "--out",
        fifo.to_str().unwrap(),
        sample.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = reader.join().unwrap();
    assert!(text.contains("[[roads]]"), "{text}");
}

/// #37 item 5: one far-future row poisons nothing but itself. On 0bddbb9 a truck's first row dated 2150
/// made the other 199 of 200 rows `time_backwards`, and one such row after line 202 of a day's file,
/// replayed with the next day's file, gave 1 `time_jump` and 5,063 `time_backwards` (the merge ordered
/// the rest of the day after the next day); so did one row of another truck in the middle of a day's
/// file (found on this fix: that truck had no other row in the file to judge it by).
#[test]
fn a_far_future_row_is_the_only_row_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data");
    let day = std::fs::read_to_string(data.join("HT101_2019-07-01.csv")).unwrap();
    let lines: Vec<&str> = day.lines().collect();
    let far = |line: &str| {
        let mut fields: Vec<&str> = line.split(',').collect();
        fields[1] = "2150-01-01 00:00:00.000";
        fields.join(",")
    };
    let replay = |name: &str, logs: &[&Path]| -> serde_json::Value {
        let out = dir.path().join(format!("out-{name}"));
        let mut args = vec!["replay", "--json", "--out", out.to_str().unwrap()];
        args.extend(logs.iter().map(|p| p.to_str().unwrap()));
        let o = haulmon(&args);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        summary["rows"].clone()
    };

    // The truck's first row.
    let mut first = vec![lines[0].to_string(), far(lines[1])];
    first.extend(lines[2..201].iter().map(|l| l.to_string()));
    let path = dir.path().join("first.csv");
    std::fs::write(&path, first.join("\n") + "\n").unwrap();
    let rows = replay("first", &[&path]);
    assert_eq!(rows["rejected_by_reason"]["time_jump"], 1, "{rows}");
    assert_eq!(rows["rejected"], 1, "{rows}");
    assert_eq!(rows["accepted"], 199, "{rows}");

    // A row inside the day, replayed with the next day.
    let mut inside: Vec<String> = lines[..202].iter().map(|l| l.to_string()).collect();
    inside.push(far(lines[202]));
    inside.extend(lines[202..].iter().map(|l| l.to_string()));
    let path = dir.path().join("HT101_2019-07-01.csv");
    std::fs::write(&path, inside.join("\n") + "\n").unwrap();
    let next_day = data.join("HT101_2019-07-02.csv");
    let clean = replay("clean", &[&data.join("HT101_2019-07-01.csv"), &next_day]);
    let rows = replay("inside", &[&path, &next_day]);
    assert_eq!(rows["rejected_by_reason"]["time_jump"], 1, "{rows}");
    assert_eq!(
        rows["rejected"].as_u64(),
        clean["rejected"].as_u64().map(|n| n + 1),
        "{rows}"
    );
    assert_eq!(rows["accepted"], clean["accepted"], "{rows}");
    // A fleet file: one row of another truck, dated 2150, in the middle of HT201's day.
    let other = std::fs::read_to_string(data.join("HT201_2019-07-01.csv")).unwrap();
    let other: Vec<&str> = other.lines().collect();
    let mut fleet: Vec<String> = other[..300].iter().map(|l| l.to_string()).collect();
    fleet.push(far(lines[300]));
    fleet.extend(other[300..].iter().map(|l| l.to_string()));
    let path = dir.path().join("fleet.csv");
    std::fs::write(&path, fleet.join("\n") + "\n").unwrap();
    let next_day = data.join("HT201_2019-07-02.csv");
    let clean = replay(
        "clean-fleet",
        &[&data.join("HT201_2019-07-01.csv"), &next_day],
    );
    let rows = replay("fleet", &[&path, &next_day]);
    assert_eq!(rows["rejected_by_reason"]["time_jump"], 1, "{rows}");
    assert_eq!(
        rows["rejected"].as_u64(),
        clean["rejected"].as_u64().map(|n| n + 1),
        "{rows}"
    );
    assert_eq!(rows["accepted"], clean["accepted"], "{rows}");

    let kept = std::fs::read_to_string(dir.path().join("out-inside/rejected.csv")).unwrap();
    assert!(
        kept.lines()
            .any(|l| l.contains("HT101_2019-07-01.csv,203,") && l.contains("2150-01-01")),
        "the far row is named by its file and line: {kept}"
    );
}

/// A rejected row's reason quotes the field it is about, which the raw column holds whole already: a
/// row of one 60 kB field was written twice over (found from outside on this fixes: 10,000 such
/// rows from a 1.3 MB gzip wrote 1.2 GB). The reason is cut to 512 bytes; the raw row stays whole.
#[test]
fn a_rejected_rows_reason_is_short_and_its_raw_row_whole() {
    let dir = tempfile::tempdir().unwrap();
    let sample = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv"),
    )
    .unwrap();
    let lines: Vec<&str> = sample.lines().collect();
    let mut fields: Vec<String> = lines[2].split(',').map(String::from).collect();
    fields[7] = "9x".repeat(30_000);
    let wide = fields.join(",");
    let log = dir.path().join("wide.csv");
    std::fs::write(&log, format!("{}\n{}\n{wide}\n", lines[0], lines[1])).unwrap();
    let out = dir.path().join("o");
    let o = haulmon(&[
        "replay",
        "--out",
        out.to_str().unwrap(),
        log.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut rdr = csv::Reader::from_path(out.join("rejected.csv")).unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 1);
    let (reason, raw) = (&rows[0][3], &rows[0][4]);
    assert!(
        reason.len() <= 512,
        "{} bytes: {}",
        reason.len(),
        &reason[..80]
    );
    assert_eq!(raw, wide, "the raw row is whole");
}

/// Replay's streamed outputs (alerts, rejected rows, incidents, the recording) linked to /dev/null are
/// written through and the run ends well: the final sync of a device answered EINVAL and the replay
/// failed after writing everything (found from outside on this fixes).
#[test]
fn streamed_outputs_write_through_to_dev_null() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    std::fs::create_dir(&out).unwrap();
    let names = [
        "alerts.jsonl",
        "rejected.csv",
        "incidents.jsonl",
        "recording.mcap",
    ];
    for name in names {
        std::os::unix::fs::symlink("/dev/null", out.join(name)).unwrap();
    }
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv");
    let o = haulmon(&[
        "replay",
        "--out",
        out.to_str().unwrap(),
        sample.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.join("summary.json").is_file());
    for name in names {
        let meta = std::fs::symlink_metadata(out.join(name)).unwrap();
        assert!(meta.file_type().is_symlink(), "{name} is still the link");
    }
}

/// Rejected rows of a long field are held in bounded memory on their way to rejected.csv: rows of a
/// 1 MB equipment id were queued and handed on 1,024 and 2,048 at a time, 2.9 GB for a 1.5 MB gzip (the
/// second outside attack on this fixes).
#[test]
fn rejected_rows_of_a_long_field_are_held_in_bounded_memory() {
    use std::io::Write as _;
    warm_calibration_cache();
    let dir = tempfile::tempdir().unwrap();
    let sample = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv"),
    )
    .unwrap();
    let lines: Vec<&str> = sample.lines().collect();
    let mut fields: Vec<String> = lines[1].split(',').map(String::from).collect();
    fields[2] = "Q".repeat(1_000_000);
    let wide = fields.join(",") + "\n";
    let gz = dir.path().join("wide.csv.gz");
    let mut gzip = std::process::Command::new("gzip")
        .arg("-1")
        .stdin(std::process::Stdio::piped())
        .stdout(std::fs::File::create(&gz).unwrap())
        .spawn()
        .unwrap();
    {
        let mut input = gzip.stdin.take().unwrap();
        input
            .write_all(format!("{}\n{}\n", lines[0], lines[1]).as_bytes())
            .unwrap();
        for _ in 0..300 {
            input.write_all(wide.as_bytes()).unwrap();
        }
    }
    assert!(gzip.wait().unwrap().success());
    let config = dir.path().join("c.toml");
    std::fs::write(&config, "[log]\nmax_record_bytes = 1048576\n").unwrap();
    let out = dir.path().join("o");
    let (code, err, peak_mib) = run_measured(
        &[
            "replay",
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            gz.to_str().unwrap(),
        ],
        std::process::Stdio::null(),
    );
    assert_eq!(code, 0, "{err}");
    assert!(peak_mib < 64, "peak {peak_mib} MiB");
}

/// Many files each with one long line, and many files each with megabytes of junk after their first
/// row, are read in memory bounded across the files (found from outside: 350 files of one 1 MiB line of
/// commas aborted within 2 GB, 2.26 GB uncapped, each reader keeping its longest line's room; 350 files
/// of 4 MB of junk held 1.6 GB read ahead). Now a long line's room is given back after it and the files
/// of one merge read ahead at most 64 MiB together: 116 MB for the 350 files of a long line.
#[test]
fn many_files_of_long_lines_or_junk_are_read_in_memory_bounded_across_them() {
    use std::io::Write as _;
    let dir = tempfile::tempdir().unwrap();
    let sample = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv"),
    )
    .unwrap();
    let lines: Vec<&str> = sample.lines().collect();
    let commas = ",".repeat((1 << 20) - 10);
    let junk = format!("{}\n", "x".repeat(1000)).repeat(4000);
    for (folder, filler, files) in [("long", &commas, 60), ("junk", &junk, 40)] {
        let at = dir.path().join(folder);
        std::fs::create_dir(&at).unwrap();
        for k in 0..files {
            let mut f = std::io::BufWriter::new(
                std::fs::File::create(at.join(format!("f{k:03}.csv"))).unwrap(),
            );
            writeln!(f, "{}\n{}\n{}", lines[0], lines[1], filler.trim_end()).unwrap();
            for l in &lines[2..40] {
                writeln!(f, "{l}").unwrap();
            }
        }
        let out = dir.path().join(format!("o-{folder}"));
        let (code, err, peak_mib) = run_measured(
            &[
                "replay",
                "--out",
                out.to_str().unwrap(),
                at.to_str().unwrap(),
            ],
            std::process::Stdio::null(),
        );
        assert_eq!(code, 0, "{folder}: {err}");
        // 60 files' 256 KiB read buffers and one long line's room; 40 files' buffers and 64 MiB read ahead.
        let limit = if folder == "long" { 96 } else { 160 };
        assert!(peak_mib < limit, "{folder}: peak {peak_mib} MiB");
    }
}
