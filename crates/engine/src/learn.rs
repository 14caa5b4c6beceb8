//! Learning the road network from logs (`haulmon site learn`, `segments.site = "learn"`): one pass over
//! the logs' accepted samples into the traces, the learner, the merge with the previous network, and the
//! site file and GeoJSON written from it (docs/ROADS.md). Rejected rows are skipped here; replay counts
//! them on its own pass.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::site::Site;
use haulmon_core::time::format_utc_ms;
use haulmon_ingest::csv::{LogError, RowSchema};
use haulmon_ingest::{LogMerge, Next};
use haulmon_roads::network::{self, Merged};
use haulmon_roads::{TraceParams, Traces};

/// Why a network could not be learned.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error("cannot learn a road network from {logs}: {problem}")]
    Traces {
        logs: String,
        #[source]
        problem: haulmon_roads::TraceError,
    },
    #[error("cannot write {path}: {source}")]
    Write {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// A learned and merged network, with what it was learned from.
pub struct Outcome {
    pub merged: Merged,
    pub samples: u64,
    pub moving_with_position: u64,
    /// Log time of the first and last sample with a position, ms.
    pub span_ms: (i64, i64),
    /// The windows too thin to judge the network by, each of which kept the one before it, in words
    /// (`roads.min_window_hours`, `min_window_samples`; docs/ROADS.md).
    pub thin_windows: Vec<String>,
}

impl Outcome {
    /// The comment lines on top of the written file.
    pub fn header(&self, logs: usize) -> Vec<String> {
        let mut lines = vec![
            "Road network learned by `haulmon site learn` (docs/ROADS.md) from the trucks' positions:".into(),
            format!(
                "{logs} log file(s), {} samples ({} moving with a position), {} to {}.",
                self.samples,
                self.moving_with_position,
                format_utc_ms(self.span_ms.0),
                format_utc_ms(self.span_ms.1)
            ),
            format!(
                "{} roads ({} retired), {} nodes, {} areas.",
                self.merged.site.roads.len(),
                self.merged.site.roads.iter().filter(|r| r.retired).count(),
                self.merged.site.nodes.len(),
                self.merged.site.areas.len()
            ),
        ];
        lines.extend(self.notes());
        lines
    }

    /// What was kept for want of evidence: thin windows and roads whose ends no traffic reached.
    pub fn notes(&self) -> Vec<String> {
        let mut notes: Vec<String> = self
            .thin_windows
            .iter()
            .map(|w| format!("{w}: the network before it was kept."))
            .collect();
        if !self.merged.unseen.is_empty() {
            notes.push(format!(
                "Not driven, and no traffic reached their ends, so kept as they were: {}.",
                self.merged.unseen.join(", ")
            ));
        }
        notes
    }
}

/// Learn from `logs` and merge into `previous` (ids kept, docs/ROADS.md); a fresh network takes its
/// segment length and road section from `base`.
pub fn learn_from_logs(
    config: &Config,
    logs: &[PathBuf],
    previous: Option<&Site>,
    base: &Site,
) -> Result<Outcome, LearnError> {
    let mut steps = learn_by_window(config, logs, previous, base, None)?;
    Ok(steps
        .pop()
        .expect("one window without a window length")
        .outcome)
}

/// A network learned from one window of the logs, for the samples from `from_ms` on.
pub struct Step {
    pub from_ms: i64,
    pub outcome: Outcome,
}

/// Learn from consecutive windows of `window_ms` of log time (from the first sample's), each merged
/// into the network before it, so that a replay of a month sees each week's roads; `None`: one window.
/// A window that shows no road (no or too few moving positioned samples), or that is too thin to judge
/// a network by ([`haulmon_roads::judge`]) when there is one before it, keeps the network before it (no
/// step, a warning; the last step's `thin_windows` lists the thin ones). When only thin windows follow
/// `previous`, the one step is `previous` as it was; when no window shows a network, the error says why.
pub fn learn_by_window(
    config: &Config,
    logs: &[PathBuf],
    previous: Option<&Site>,
    base: &Site,
    window_ms: Option<i64>,
) -> Result<Vec<Step>, LearnError> {
    let _span = tracing::info_span!("learn roads", files = logs.len()).entered();
    let fleet = Arc::new(Fleet::from_config(config));
    let schema = Arc::new(RowSchema::new(config, fleet));
    let mut merge = LogMerge::open(logs, schema)?;
    let names = || {
        logs.iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut steps: Vec<Step> = Vec::new();
    let mut window: Option<(i64, Traces)> = None;
    // A window that shows no road (too few moving samples) keeps the network before it; only when no
    // window shows one is it an error.
    let mut problem: Option<haulmon_roads::TraceError> = None;
    let mut thin: Vec<String> = Vec::new();
    let mut kept: Option<Step> = None;
    let mut close = |start_ms: i64, traces: Traces, steps: &mut Vec<Step>| {
        if traces.moving_with_position == 0 {
            return;
        }
        let before = steps.last().map(|s| &s.outcome.merged.site).or(previous);
        if let (Some(before), Err(p)) = (before, haulmon_roads::judge(&traces, &config.roads)) {
            tracing::warn!(
                from = %format_utc_ms(start_ms),
                problem = %p,
                "this window is too thin to judge the road network by; the one before it stays"
            );
            thin.push(format!("The window from {}: {p}", format_utc_ms(start_ms)));
            if steps.is_empty() && kept.is_none() {
                kept = Some(Step {
                    from_ms: start_ms,
                    outcome: Outcome {
                        merged: Merged {
                            unchanged: before.roads.len(),
                            site: before.clone(),
                            changes: Vec::new(),
                            unseen: Vec::new(),
                        },
                        samples: traces.samples,
                        moving_with_position: traces.moving_with_position,
                        span_ms: traces.span_ms.expect("moving samples have positions"),
                        thin_windows: Vec::new(),
                    },
                });
            }
            return;
        }
        let learned = match haulmon_roads::learn(&traces, &config.roads) {
            Ok(l) => l,
            Err(p) => {
                tracing::warn!(
                    from = %format_utc_ms(start_ms),
                    problem = %p,
                    "no road network learned from this window; the one before it stays"
                );
                problem = Some(p);
                return;
            }
        };
        let span_ms = traces.span_ms.expect("moving samples have positions");
        let merged = network::merge_learned(
            before,
            base,
            &learned,
            traces.origin(),
            &config.roads,
            (&format_utc_ms(span_ms.0), &format_utc_ms(span_ms.1)),
        );
        tracing::info!(
            from = %format_utc_ms(start_ms),
            roads = merged.site.roads.len(),
            changes = merged.changes.len(),
            "road network learned"
        );
        if !merged.unseen.is_empty() {
            tracing::warn!(
                from = %format_utc_ms(start_ms),
                roads = %merged.unseen.join(", "),
                "roads not driven in this window, and no traffic reached their ends: kept as they were"
            );
        }
        steps.push(Step {
            from_ms: start_ms,
            outcome: Outcome {
                merged,
                samples: traces.samples,
                moving_with_position: traces.moving_with_position,
                span_ms,
                thin_windows: Vec::new(),
            },
        });
    };
    let params = TraceParams::from(&config.roads);
    let mut batch = Vec::with_capacity(crate::pipeline::BATCH);
    let mut ended = false;
    while !ended {
        match merge.next_into(&mut batch)? {
            Some(Next::Accepted) if batch.len() < crate::pipeline::BATCH => continue,
            Some(Next::Accepted) => {}
            Some(Next::Rejected(_)) => continue,
            None => ended = true,
        }
        for s in batch.drain(..) {
            let (start, traces) = window.get_or_insert_with(|| {
                let origin = previous.and_then(|p| p.geodetic_origin);
                (s.time_ms, Traces::with_origin(params, origin))
            });
            if let Some(w) = window_ms.filter(|&w| s.time_ms >= *start + w) {
                let k = (s.time_ms - *start) / w;
                let next = Traces::with_origin(params, traces.origin());
                let done = std::mem::replace(traces, next);
                close(*start, done, &mut steps);
                *start += k * w;
            }
            traces.add(&s);
        }
    }
    if let Some((start, traces)) = window {
        close(start, traces, &mut steps);
    }
    for (file, why) in &merge.unusable_files {
        // Escaped: a name with a line break or a terminal escape stays one line.
        tracing::warn!(
            "{} is not a usable log ({})",
            file.escape_debug(),
            why.escape_debug()
        );
    }
    if steps.is_empty() {
        steps.extend(kept);
    }
    if let Some(last) = steps.last_mut() {
        last.outcome.thin_windows = thin;
    }
    if steps.is_empty() {
        return Err(LearnError::Traces {
            logs: names(),
            problem: problem.unwrap_or(haulmon_roads::TraceError::NoPositions),
        });
    }
    Ok(steps)
}

/// Write the network's site file and, given a path, its GeoJSON view (each through a temporary file
/// renamed into place, so a reader never sees half a file).
pub fn write(
    outcome: &Outcome,
    logs: usize,
    site_path: &Path,
    geojson_path: Option<&Path>,
) -> Result<(), LearnError> {
    let text = network::site_toml(&outcome.merged.site, &outcome.header(logs));
    write_atomically(site_path, text.as_bytes())?;
    if let Some(p) = geojson_path {
        let json = serde_json::to_vec_pretty(&network::geojson(&outcome.merged.site))
            .expect("GeoJSON serialises");
        write_atomically(p, &json)?;
        // A projected mine grid: `NAME.grid.geojson` beside `NAME.geojson`, on the grid.
        if let Some(grid) = network::grid_geojson(&outcome.merged.site) {
            let json = serde_json::to_vec_pretty(&grid).expect("GeoJSON serialises");
            write_atomically(&grid_path(p), &json)?;
        }
    }
    Ok(())
}

/// Where a GeoJSON file's mine-grid twin goes: `x.geojson` -> `x.grid.geojson` (`x` + `.grid.geojson`
/// for another name).
pub fn grid_path(geojson: &Path) -> std::path::PathBuf {
    let name = geojson
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name.strip_suffix(".geojson").unwrap_or(&name);
    geojson.with_file_name(format!("{stem}.grid.geojson"))
}

/// [`crate::durable::write_atomically`] (temporary file, fsync, rename, fsync of the folder), its error
/// naming the file.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    crate::durable::write_atomically(path, bytes).map_err(|source| LearnError::Write {
        path: path.display().to_string(),
        source,
    })
}

/// The base of a fresh network: the built-in site's segment length, and its road section when the
/// config has it, else the config's first.
pub fn base_site(config: &Config) -> Site {
    let mut base = Site::default_site();
    if !config.road_sections.contains_key(&base.section) {
        if let Some(first) = config.road_sections.keys().next() {
            base.section = first.clone();
        }
    }
    base
}
