//! The road network learned inside the daemon (`segments.site = "learn"`, docs/ROADS.md "In the
//! daemon"): the trucks' traces of the current window are kept as samples are analysed; when a window of
//! `roads.relearn_days` of log time closes (windows aligned to the Unix epoch), its traces are learned
//! on a thread of their own and merged into the network in force, ids kept. While there is no network
//! yet, the traces so far are tried every `roads.first_learn_hours` of log time, so a new site gets its
//! roads within hours, not at the end of the first window.
//!
//! Every network taken is kept as `networks/n{index}-d{due}.toml`: `index` is the number of samples
//! journaled before the first batch analysed on it, `due` the log time (ms) whose crossing asked for it.
//! They are the record a restart rebuilds from: the snapshot says which network was in force, and the
//! journal replay takes each later file at its index, so a rebuilt analysis is the one an uninterrupted
//! run made. The window's traces (and a learn under way) are in the snapshot too. The newest network is
//! also `site.learned.toml` (the file a person reviews and edits: its names, sections and pinned roads
//! are what the next learn merges into) with `site.learned.geojson`, and each change is a line of
//! `road_changes.jsonl`.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use haulmon_core::config::Config;
use haulmon_core::sample::StrutSample;
use haulmon_core::site::{Site, SiteError};
use haulmon_core::snapshot::{Reader, Snap, SnapError};
use haulmon_core::time::format_utc_ms;
use haulmon_engine::analyze::segments::SiteUpdateError;
use haulmon_engine::durable::write_atomically;
use haulmon_roads::network::{self, Change};
use haulmon_roads::{TraceError, TraceParams, Traces};

/// Why a network was not learned, kept, taken or read back.
#[derive(Debug, thiserror::Error)]
pub enum RoadLearningError {
    /// A network file, or the `networks/` folder, that cannot be read, listed or created.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source}")]
    Write {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// A network file that does not parse.
    #[error(transparent)]
    Site(#[from] SiteError),
    #[error("the network in force at the snapshot (index {index}) is not in {dir}")]
    NotInForce { index: u64, dir: String },
    #[error("no road network learned from these traces: {0}")]
    Learn(#[from] TraceError),
    #[error("the road learning thread panicked")]
    Panicked,
    /// The engine refused the network.
    #[error(transparent)]
    Refused(#[from] SiteUpdateError),
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> RoadLearningError + '_ {
    move |source| RoadLearningError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// [`write_atomically`], its error naming the file.
fn write_file(path: &Path, bytes: &[u8]) -> Result<(), RoadLearningError> {
    write_atomically(path, bytes).map_err(|source| RoadLearningError::Write {
        path: path.display().to_string(),
        source,
    })
}

/// One network file of `networks/`.
#[derive(Debug, Clone)]
struct NetworkFile {
    index: u64,
    due_ms: i64,
    path: PathBuf,
}

/// Traces handed to the learner, and the log time whose crossing asked for them.
#[derive(Debug, Clone)]
struct Job {
    due_ms: i64,
    traces: Arc<Traces>,
}

/// A learn under way.
struct Running {
    job: Job,
    /// The merged network and the seconds the learn took.
    handle: std::thread::JoinHandle<Result<(network::Merged, f64), TraceError>>,
}

/// A network the daemon has just taken: apply it to the engine and tell the feed.
pub struct Taken {
    pub site: Site,
    pub changes: Vec<Change>,
    pub geojson: String,
}

pub struct RoadLearning {
    out: PathBuf,
    dir: PathBuf,
    roads: haulmon_core::config::Roads,
    base: Site,
    window_ms: Option<i64>,
    attempt_ms: i64,
    // What a snapshot keeps (the schedule follows the samples alone, so a rebuild repeats it):
    /// Start of the current window, log time ms.
    window_start_ms: Option<i64>,
    /// While no network is in force: the next log time at which the traces so far are tried.
    next_attempt_ms: Option<i64>,
    /// The newest sample time seen.
    newest_ms: Option<i64>,
    traces: Traces,
    queue: VecDeque<Job>,
    // Not state: a learn under way is saved as its job; the files are on disk.
    running: Option<Running>,
    files: Vec<NetworkFile>,
    /// How many of `files` are in force (the last of them is the network).
    applied: usize,
    /// False while the analysis is rebuilt from the journal: no learn starts then, the files are taken.
    live: bool,
    /// Roads of the network in force, not retired.
    roads_in_force: usize,
}

fn open_roads(site: &Site) -> usize {
    site.roads.iter().filter(|r| !r.retired).count()
}

fn align_down(t: i64, step: i64) -> i64 {
    t.div_euclid(step) * step
}

/// The network files in `dir`, by index.
fn list_files(dir: &Path) -> std::io::Result<Vec<NetworkFile>> {
    let mut files = Vec::new();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(files),
        Err(e) => return Err(e),
    };
    for entry in entries {
        let entry = entry?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let parsed = name
            .strip_prefix('n')
            .and_then(|r| r.strip_suffix(".toml"))
            .and_then(|r| r.split_once("-d"))
            .and_then(|(i, d)| Some((i.parse::<u64>().ok()?, d.parse::<i64>().ok()?)));
        if let Some((index, due_ms)) = parsed {
            files.push(NetworkFile {
                index,
                due_ms,
                path: entry.path(),
            });
        }
    }
    files.sort_by_key(|f| (f.index, f.due_ms));
    Ok(files)
}

fn read_site(path: &Path) -> Result<Site, RoadLearningError> {
    let text = haulmon_core::side_file::read_to_string(path).map_err(io_err(path))?;
    Ok(Site::parse(&text, &path.display().to_string())?)
}

impl RoadLearning {
    /// The learning of the daemon in `out`, with the network files found there.
    pub fn new(config: &Config, out: &Path) -> Result<RoadLearning, RoadLearningError> {
        let dir = out.join("networks");
        let files = list_files(&dir).map_err(io_err(&dir))?;
        let mut base = haulmon_engine::learn::base_site(config);
        base.routes.clear();
        base.roads.clear();
        base.nodes.clear();
        base.areas.clear();
        let r = &config.roads;
        Ok(RoadLearning {
            out: out.to_path_buf(),
            dir,
            roads: *r,
            base,
            window_ms: (r.relearn_days > 0.0)
                .then(|| (r.relearn_days * 86_400_000.0).round() as i64),
            attempt_ms: ((r.first_learn_hours * 3_600_000.0).round() as i64).max(1),
            window_start_ms: None,
            next_attempt_ms: None,
            newest_ms: None,
            traces: Traces::new(TraceParams::from(r)),
            queue: VecDeque::new(),
            running: None,
            files,
            applied: 0,
            live: false,
            roads_in_force: 0,
        })
    }

    /// The network in force before any file: no roads (nothing matches until the first is learned).
    pub fn empty_site(&self) -> Site {
        self.base.clone()
    }

    /// The index of the network in force (None: none yet), for the snapshot.
    pub fn in_force(&self) -> Option<u64> {
        self.applied.checked_sub(1).map(|i| self.files[i].index)
    }

    /// The network the snapshot says was in force, and mark it (and every file before it) as taken.
    pub fn restore_in_force(&mut self, index: Option<u64>) -> Result<Site, RoadLearningError> {
        let Some(index) = index else {
            self.applied = 0;
            return Ok(self.empty_site());
        };
        let Some(at) = self.files.iter().position(|f| f.index == index) else {
            return Err(RoadLearningError::NotInForce {
                index,
                dir: self.dir.display().to_string(),
            });
        };
        self.applied = at + 1;
        let site = read_site(&self.files[at].path)?;
        self.roads_in_force = open_roads(&site);
        Ok(site)
    }

    /// Roads of the network in force, not retired.
    pub fn roads_in_force(&self) -> usize {
        self.roads_in_force
    }

    /// Note a batch's samples (before the engine analyses them), in each truck's order.
    pub fn observe(&mut self, samples: &[StrutSample]) {
        for s in samples {
            let t = s.time_ms;
            if self.window_start_ms.is_none() {
                self.window_start_ms = Some(self.window_ms.map_or(t, |w| align_down(t, w)));
                self.next_attempt_ms = Some(align_down(t, self.attempt_ms) + self.attempt_ms);
            }
            if self.newest_ms.is_none_or(|n| t > n) {
                self.newest_ms = Some(t);
                self.crossed(t);
            }
            self.traces.add(s);
        }
    }

    /// The log time reached `t`: close the window, or try the traces so far.
    fn crossed(&mut self, t: i64) {
        let params = TraceParams::from(&self.roads);
        if let (Some(w), Some(start)) = (self.window_ms, self.window_start_ms) {
            if t >= start + w {
                let due_ms = start + w;
                let next = Traces::with_origin(params, self.traces.origin());
                let traces = std::mem::replace(&mut self.traces, next);
                self.window_start_ms = Some(align_down(t, w));
                // Without a network in force yet, the tries go on, from the new window's traces.
                self.next_attempt_ms = self
                    .next_attempt_ms
                    .map(|_| align_down(t, self.attempt_ms) + self.attempt_ms);
                self.ask(due_ms, traces);
                return;
            }
        }
        if let Some(next) = self.next_attempt_ms.filter(|&n| t >= n) {
            if self.applied > 0 {
                // A network is in force: the windows take it from here.
                self.next_attempt_ms = None;
                return;
            }
            self.next_attempt_ms = Some(align_down(t, self.attempt_ms) + self.attempt_ms);
            // Not while one is on its way (under way, asked for, or, rebuilding, a file not reached
            // yet: the run before the restart was learning then).
            let on_its_way =
                self.applied < self.files.len() || self.running.is_some() || !self.queue.is_empty();
            if !on_its_way {
                self.ask(next, self.traces.clone());
            }
        }
    }

    fn ask(&mut self, due_ms: i64, traces: Traces) {
        if traces.moving_with_position == 0 {
            return;
        }
        // A network this crossing asked for before a restart is on disk: it is taken at its index.
        if self.files.iter().any(|f| f.due_ms == due_ms) {
            return;
        }
        self.queue.push_back(Job {
            due_ms,
            traces: Arc::new(traces),
        });
        self.start();
    }

    /// From now on learns start (after the rebuild from the journal).
    pub fn go_live(&mut self) {
        self.live = true;
        self.start();
    }

    fn start(&mut self) {
        if !self.live || self.running.is_some() {
            return;
        }
        let Some(job) = self.queue.pop_front() else {
            return;
        };
        // The reviewed file is what the next learn merges into (hand edits: names, sections, pinned);
        // the network in force when there is none or it does not parse.
        let reviewed = self.out.join("site.learned.toml");
        let previous = read_site(&reviewed).ok().or_else(|| {
            self.applied
                .checked_sub(1)
                .and_then(|i| read_site(&self.files[i].path).ok())
        });
        let (roads, base, traces) = (self.roads, self.base.clone(), job.traces.clone());
        let handle = std::thread::Builder::new()
            .name("road-learning".into())
            .spawn(move || {
                let started = std::time::Instant::now();
                // A window too thin to judge keeps the network in force (docs/ROADS.md).
                if previous.is_some() {
                    haulmon_roads::judge(&traces, &roads)?;
                }
                let learned = haulmon_roads::learn(&traces, &roads)?;
                let span = traces.span_ms.expect("moving samples have positions");
                let merged = network::merge_learned(
                    previous.as_ref(),
                    &base,
                    &learned,
                    traces.origin(),
                    &roads,
                    (&format_utc_ms(span.0), &format_utc_ms(span.1)),
                );
                Ok((merged, started.elapsed().as_secs_f64()))
            });
        match handle {
            Ok(handle) => self.running = Some(Running { job, handle }),
            Err(e) => {
                tracing::error!("road learning not started (no thread): {e}; tried again later");
                self.queue.push_front(job);
            }
        }
    }

    /// Between batches, live: a learn that has finished is offered to `take` (the engine) from
    /// `index` (samples journaled so far); taken, it is kept as a file (written before `take` sees it,
    /// removed again when refused). Never waits for a learn under way.
    pub fn poll(
        &mut self,
        index: u64,
        take: &mut dyn FnMut(&Site) -> Result<(), SiteUpdateError>,
    ) -> Option<Result<Taken, RoadLearningError>> {
        if !self.running.as_ref()?.handle.is_finished() {
            return None;
        }
        let Running { job, handle } = self.running.take().expect("checked");
        let outcome = match handle.join() {
            Ok(Ok((merged, seconds))) => {
                tracing::info!(
                    due = %format_utc_ms(job.due_ms),
                    seconds,
                    cells = job.traces.cells.len(),
                    "road network learned"
                );
                if !merged.unseen.is_empty() {
                    tracing::warn!(
                        due = %format_utc_ms(job.due_ms),
                        roads = %merged.unseen.join(", "),
                        "roads not driven in this window, and no traffic reached their ends: kept as \
                         they were"
                    );
                }
                self.keep(index, &job, merged, take)
            }
            Ok(Err(problem)) => Err(problem.into()),
            Err(_) => Err(RoadLearningError::Panicked),
        };
        if let Err(problem) = &outcome {
            tracing::warn!(
                due = %format_utc_ms(job.due_ms),
                %problem,
                "road network not taken; the one in force stays"
            );
        }
        self.start();
        Some(outcome)
    }

    /// The network file of `index`, parsed back (the analysis takes the file, as a rebuild will), then
    /// offered to `take`; kept, it is also the reviewed file and its changes go to road_changes.jsonl.
    fn keep(
        &mut self,
        index: u64,
        job: &Job,
        merged: network::Merged,
        take: &mut dyn FnMut(&Site) -> Result<(), SiteUpdateError>,
    ) -> Result<Taken, RoadLearningError> {
        std::fs::create_dir_all(&self.dir).map_err(io_err(&self.dir))?;
        let span = job.traces.span_ms.unwrap_or_default();
        let mut header = vec![
            "Road network learned by `haulmon run` (docs/ROADS.md) from the trucks' positions:".into(),
            format!(
                "{} samples ({} moving with a position), {} to {}; in force from journaled sample {index}.",
                job.traces.samples,
                job.traces.moving_with_position,
                format_utc_ms(span.0),
                format_utc_ms(span.1)
            ),
        ];
        if !merged.unseen.is_empty() {
            header.push(format!(
                "Not driven, and no traffic reached their ends, so kept as they were: {}.",
                merged.unseen.join(", ")
            ));
        }
        let text = network::site_toml(&merged.site, &header);
        let path = self.dir.join(format!("n{index:016}-d{}.toml", job.due_ms));
        let site = Site::parse(&text, &path.display().to_string())?;
        write_file(&path, text.as_bytes())?;
        if let Err(problem) = take(&site) {
            let _ = std::fs::remove_file(&path);
            return Err(problem.into());
        }
        self.files.push(NetworkFile {
            index,
            due_ms: job.due_ms,
            path,
        });
        self.applied = self.files.len();
        self.roads_in_force = open_roads(&site);
        let geojson = serde_json::to_string(&network::geojson(&site)).expect("GeoJSON serialises");
        // The views for people: a failure to write them is reported, the network is in force anyway.
        let grid = network::grid_geojson(&site)
            .map(|v| serde_json::to_string(&v).expect("GeoJSON serialises"));
        let mut views = vec![
            ("site.learned.toml", text.as_bytes()),
            ("site.learned.geojson", geojson.as_bytes()),
        ];
        if let Some(g) = &grid {
            views.push(("site.learned.grid.geojson", g.as_bytes()));
        }
        for (name, bytes) in views {
            if let Err(e) = write_file(&self.out.join(name), bytes) {
                tracing::error!("{e}");
            }
        }
        let changes_path = self.out.join("road_changes.jsonl");
        if let Err(e) = append_changes(&changes_path, job.due_ms, &merged.changes) {
            tracing::error!("{}: {e}", changes_path.display());
        }
        Ok(Taken {
            site,
            changes: merged.changes,
            geojson,
        })
    }

    /// While rebuilding: the files due by `index` (taken then by the run before the restart).
    pub fn due_files(&mut self, index: u64) -> Vec<Result<Site, RoadLearningError>> {
        let mut due = Vec::new();
        while self.applied < self.files.len() && self.files[self.applied].index <= index {
            let site = read_site(&self.files[self.applied].path);
            if let Ok(site) = &site {
                self.roads_in_force = open_roads(site);
            }
            due.push(site);
            self.applied += 1;
        }
        due
    }

    /// After the rebuild: files left (their index beyond the journal a power cut shortened) are taken now.
    pub fn remaining_files(&mut self) -> Vec<Result<Site, RoadLearningError>> {
        self.due_files(u64::MAX)
    }

    /// The schedule, the window's traces and the learns asked for (the one under way first).
    pub fn save_state(&self, out: &mut Vec<u8>) {
        self.window_start_ms.save(out);
        self.next_attempt_ms.save(out);
        self.newest_ms.save(out);
        self.traces.save_state(out);
        let jobs: Vec<&Job> = self
            .running
            .iter()
            .map(|r| &r.job)
            .chain(self.queue.iter())
            .collect();
        jobs.len().save(out);
        for j in jobs {
            j.due_ms.save(out);
            j.traces.save_state(out);
        }
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        let params = TraceParams::from(&self.roads);
        self.window_start_ms = Snap::load(r)?;
        self.next_attempt_ms = Snap::load(r)?;
        self.newest_ms = Snap::load(r)?;
        self.traces = Traces::load_state(params, r)?;
        let n: usize = Snap::load(r)?;
        if n > r.remaining() {
            return Err(SnapError(format!(
                "{n} road learns with {} bytes left",
                r.remaining()
            )));
        }
        self.queue.clear();
        for _ in 0..n {
            let due_ms: i64 = Snap::load(r)?;
            let traces = Traces::load_state(params, r)?;
            if !self.files.iter().any(|f| f.due_ms == due_ms) {
                self.queue.push_back(Job {
                    due_ms,
                    traces: Arc::new(traces),
                });
            }
        }
        Ok(())
    }
}

/// One line per change, with the log time the learn was asked at (`from`), appended and synced.
fn append_changes(path: &Path, due_ms: i64, changes: &[Change]) -> std::io::Result<()> {
    use std::io::Write;
    if changes.is_empty() {
        return Ok(());
    }
    let mut lines = String::new();
    for change in changes {
        let mut line = change.to_json();
        line["from"] = format_utc_ms(due_ms).into();
        lines += &format!("{line}\n");
    }
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)?;
    f.write_all(lines.as_bytes())?;
    f.sync_data()
}

#[cfg(test)]
mod tests {
    use super::*;
    use haulmon_core::sample::PositionKind;

    const DAY0_MS: i64 = 1_561_939_200_000; // 2019-07-01T00:00:00Z
    const HOUR_MS: i64 = 3_600_000;

    fn moving(time_ms: i64, x: f64) -> StrutSample {
        StrutSample {
            time_ms,
            pos_a: x,
            pos_b: 0.0,
            pos_c: 100.0,
            speed_mps: 10.0,
            position_kind: PositionKind::Grid as u8,
            ..Default::default()
        }
    }

    fn dues(l: &RoadLearning) -> Vec<i64> {
        l.queue.iter().map(|j| j.due_ms - DAY0_MS).collect()
    }

    /// Not live (as while rebuilding), so the learns asked for wait in the queue and can be looked at.
    #[test]
    fn windows_close_at_their_aligned_ends_and_first_tries_wait_for_the_one_asked() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = Config::default();
        config.roads.relearn_days = 1.0;
        config.roads.first_learn_hours = 1.0;
        let mut l = RoadLearning::new(&config, dir.path()).unwrap();
        // Three hours from 12:30, one sample a second back and forth along 1 km.
        let batch: Vec<StrutSample> = (0..3 * 3600)
            .map(|k| {
                moving(
                    DAY0_MS + 12 * HOUR_MS + HOUR_MS / 2 + k * 1000,
                    (k % 100) as f64 * 10.0,
                )
            })
            .collect();
        l.observe(&batch);
        // The first try at 13:00; those at 14:00 and 15:00 wait for it (nothing in force yet).
        assert_eq!(dues(&l), vec![13 * HOUR_MS]);
        assert_eq!(l.queue[0].traces.moving_with_position, 1800);
        assert_eq!(l.window_start_ms, Some(DAY0_MS));
        // The next day: the day's window closes at midnight, with all of its traces.
        l.observe(&[moving(DAY0_MS + 24 * HOUR_MS + 5000, 0.0)]);
        assert_eq!(dues(&l), vec![13 * HOUR_MS, 24 * HOUR_MS]);
        assert_eq!(l.queue[1].traces.moving_with_position, 3 * 3600);
        assert_eq!(l.window_start_ms, Some(DAY0_MS + 24 * HOUR_MS));
        assert_eq!(l.traces.moving_with_position, 1);

        // The schedule, the traces and the queue come back from a snapshot; a crossing that a network
        // file answers asks nothing.
        let mut bytes = Vec::new();
        l.save_state(&mut bytes);
        std::fs::create_dir_all(dir.path().join("networks")).unwrap();
        std::fs::write(
            dir.path().join(format!(
                "networks/n{:016}-d{}.toml",
                5,
                DAY0_MS + 13 * HOUR_MS
            )),
            "",
        )
        .unwrap();
        let mut back = RoadLearning::new(&config, dir.path()).unwrap();
        back.load_state(&mut Reader::new(&bytes)).unwrap();
        assert_eq!(dues(&back), vec![24 * HOUR_MS]);
        assert_eq!(back.window_start_ms, l.window_start_ms);
        assert_eq!(back.next_attempt_ms, l.next_attempt_ms);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        l.traces.save_state(&mut a);
        back.traces.save_state(&mut b);
        assert_eq!(a, b);
        // Cut short: an error, not a panic.
        let mut cut = RoadLearning::new(&config, dir.path()).unwrap();
        assert!(cut
            .load_state(&mut Reader::new(&bytes[..bytes.len() - 3]))
            .is_err());
    }

    /// The learn under way, waited for (at most 30 s).
    fn finished(
        l: &mut RoadLearning,
        index: u64,
        taken: &mut Vec<Site>,
    ) -> Result<Taken, RoadLearningError> {
        for _ in 0..3000 {
            let mut take = |s: &Site| {
                taken.push(s.clone());
                Ok(())
            };
            if let Some(outcome) = l.poll(index, &mut take) {
                return outcome;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        panic!("no learn finished in 30 s");
    }

    /// Seven hours of trucks on a 1 km road, then a day with 40 minutes of them: that day's window is
    /// too thin to judge the network by, and the network in force stays (before, a window that thin
    /// retired the roads it did not show; found from outside on #38).
    #[test]
    fn a_window_too_thin_to_judge_keeps_the_network_in_force() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = Config::default();
        config.roads.relearn_days = 1.0;
        let mut l = RoadLearning::new(&config, dir.path()).unwrap();
        l.go_live();
        let along = |from_ms: i64, seconds: i64| -> Vec<StrutSample> {
            (0..seconds)
                .map(|k| moving(from_ms + k * 1000, (k % 100) as f64 * 10.0))
                .collect()
        };
        let mut taken = Vec::new();
        // The first network, from the first hour.
        l.observe(&along(DAY0_MS + 12 * HOUR_MS, 3600));
        l.observe(&along(DAY0_MS + 13 * HOUR_MS, 1));
        let first = finished(&mut l, 1, &mut taken).unwrap();
        assert_eq!(open_roads(&first.site), 1);
        // The rest of the day, and the day's window closes: seven hours judge the network.
        l.observe(&along(DAY0_MS + 13 * HOUR_MS + 1000, 6 * 3600));
        l.observe(&along(DAY0_MS + 24 * HOUR_MS + 1000, 180));
        let day = finished(&mut l, 2, &mut taken).unwrap();
        assert!(day.changes.is_empty(), "{:?}", day.changes);
        // The next day's window holds 40 minutes on the road's first 400 m (it learned that stretch and
        // retired the road, covered 40 %): not taken, the network in force stays.
        let stretch: Vec<StrutSample> = (0..2400)
            .map(|k| {
                moving(
                    DAY0_MS + 24 * HOUR_MS + 200_000 + k * 1000,
                    (k % 40) as f64 * 10.0,
                )
            })
            .collect();
        l.observe(&stretch);
        l.observe(&along(DAY0_MS + 48 * HOUR_MS + 1000, 1));
        let thin = finished(&mut l, 3, &mut taken)
            .err()
            .expect("a thin window is refused");
        assert!(
            matches!(thin, RoadLearningError::Learn(TraceError::TooThin { .. })),
            "{thin}"
        );
        assert_eq!(taken.len(), 2);
        assert_eq!(l.roads_in_force(), 1);
    }
}
