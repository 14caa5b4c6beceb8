//! Typed configuration: a TOML file merged over nothing — every key has its default in the compiled-in
//! `config/default.toml`, and a user file replaces whole values key by key.
//!
//! Unknown keys are errors (`deny_unknown_fields`), and [`Config::validate`] checks the values, so a typo or
//! an impossible number is reported with the key's dotted path before any data is read.

use std::collections::BTreeMap;
use std::path::Path;

use haulmon_models::mbd::response::Response;

mod validate;
use serde::{Deserialize, Serialize};

pub use haulmon_models::truck::TruckModel;

/// The default configuration, as shipped in `config/default.toml`.
pub const DEFAULT_TOML: &str = include_str!("../../../../config/default.toml");

/// A configuration problem, naming the file (or "built-in default") and the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    /// Another file the config names (a predictor file), said as what it is.
    #[error("cannot read {what} {path}: {source}")]
    ReadFile {
        what: &'static str,
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("config {origin}: {message}")]
    Parse { origin: String, message: String },
    /// Another file the config's rules read (a predictor file), said as what it is (#37: its errors
    /// said "config").
    #[error("{what} {origin}: {message}")]
    FileParse {
        what: &'static str,
        origin: String,
        message: String,
    },
    #[error("{what} {origin}: key `{key}`: {message}")]
    FileInvalid {
        what: &'static str,
        origin: String,
        key: String,
        message: String,
    },
    #[error("config {origin}: key `{key}`: {message}")]
    Invalid {
        origin: String,
        key: String,
        message: String,
    },
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Site code written on every record.
    pub site_id: String,
    /// IANA time zone of local timestamps in the logs.
    pub time_zone: String,
    pub thresholds: Thresholds,
    pub payload_policy: PayloadPolicy,
    pub validation: Validation,
    pub log: LogFormat,
    pub recording: Recording,
    pub mlr: Mlr,
    pub segments: Segments,
    pub roads: Roads,
    pub calibration_cache: CalibrationCacheConfig,
    pub live: Live,
    pub feed: Feed,
    pub incidents: Incidents,
    pub frame_fatigue: FrameFatigue,
    /// Truck model name -> multibody model data (only models with data can be simulated).
    pub dynamics: BTreeMap<String, haulmon_models::mbd::trucks::TruckDynamics>,
    /// Road section name -> layer stack.
    pub road_sections: BTreeMap<String, haulmon_models::pavement::RoadSection>,
    /// Truck model name -> parameters.
    pub truck_models: BTreeMap<String, TruckModel>,
    /// Equipment id -> truck model name.
    pub fleet: BTreeMap<String, String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Thresholds {
    pub torsion_kpa: f64,
    pub torsion_release_kpa: f64,
    pub rough_road_dynamic_kpa: f64,
    pub rough_road_release_kpa: f64,
    pub smooth_road_dynamic_kpa: f64,
    pub baseline_time_constant_s: f64,
    pub baseline_warmup_samples: u32,
    pub min_event_duration_s: f64,
    pub max_sample_gap_s: f64,
    pub critical_factor: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PayloadPolicy {
    pub over_factor: f64,
    pub over_share_limit: f64,
    pub never_factor: f64,
    pub imbalance_roll_kpa: f64,
    pub imbalance_pitch_kpa: f64,
    pub min_cycle_samples: u32,
    pub max_cycle_gap_s: f64,
}

impl Incidents {
    fn validate(&self, bad: &dyn Fn(&str, String) -> ConfigError) -> Result<(), ConfigError> {
        // Positive, and at most what still means something: a window or a quiet time of 30 days, a
        // pressure of the strut limit (60,000 kPa, `validation.max_strut_kpa`'s default), a dropout of a
        // week, a distance of 100 km, an update a day (found from outside: 1e300 was taken for each).
        let positive = [
            ("incidents.road_window_h", self.road_window_h, 720.0),
            ("incidents.road_quiet_h", self.road_quiet_h, 720.0),
            ("incidents.truck_bias_kpa", self.truck_bias_kpa, 60_000.0),
            (
                "incidents.truck_release_kpa",
                self.truck_release_kpa,
                60_000.0,
            ),
            ("incidents.spike_kpa", self.spike_kpa, 60_000.0),
            ("incidents.dropout_min_s", self.dropout_min_s, 604_800.0),
            ("incidents.dropout_max_s", self.dropout_max_s, 604_800.0),
            (
                "incidents.dropout_min_distance_m",
                self.dropout_min_distance_m,
                100_000.0,
            ),
            (
                "incidents.dropout_through_kmh",
                self.dropout_through_kmh,
                200.0,
            ),
            ("incidents.sensor_quiet_h", self.sensor_quiet_h, 720.0),
            (
                "incidents.update_interval_min",
                self.update_interval_min,
                1440.0,
            ),
        ];
        for (key, v, max) in positive {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(bad(
                    key,
                    format!("must be a positive number of at most {max}, got {v}"),
                ));
            }
        }
        // Two equal readings in a row happen on a smooth road at the log's 0.1 kPa: a stuck channel is
        // a longer run (found from outside: 1 made every sample a stuck strut).
        if self.stuck_samples < 3 {
            return Err(bad(
                "incidents.stuck_samples",
                format!("must be at least 3, got {}", self.stuck_samples),
            ));
        }
        let counts = [
            ("incidents.road_min_trucks", self.road_min_trucks),
            ("incidents.road_min_events", self.road_min_events),
            ("incidents.load_clean_cycles", self.load_clean_cycles),
            ("incidents.truck_runs", self.truck_runs),
            (
                "incidents.truck_min_run_samples",
                self.truck_min_run_samples,
            ),
            ("incidents.stuck_samples", self.stuck_samples),
            ("incidents.spikes_for_warning", self.spikes_for_warning),
        ];
        for (key, n) in counts {
            if !(1..=100_000).contains(&n) {
                return Err(bad(key, format!("must be 1 to 100000, got {n}")));
            }
        }
        if self.truck_release_kpa > self.truck_bias_kpa {
            return Err(bad(
                "incidents.truck_release_kpa",
                "must not exceed incidents.truck_bias_kpa".into(),
            ));
        }
        if self.dropout_max_s < self.dropout_min_s {
            return Err(bad(
                "incidents.dropout_max_s",
                "must be at least incidents.dropout_min_s".into(),
            ));
        }
        Ok(())
    }
}

/// The incident layer's rules (docs/INCIDENTS.md): what makes a cause of the raw events.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Incidents {
    /// A road incident opens on a segment where at least `road_min_trucks` trucks raised
    /// `road_min_events` road events within `road_window_h`, and closes after `road_quiet_h` without one.
    pub road_min_trucks: u32,
    pub road_min_events: u32,
    pub road_window_h: f64,
    pub road_quiet_h: f64,
    /// A load incident closes after this many consecutive loaded cycles within the policy and balanced.
    pub load_clean_cycles: u32,
    /// A truck incident opens when the median static rack or roll of the truck's last `truck_runs` empty
    /// runs is beyond ± this, kPa; it closes when it is back within `truck_release_kpa`.
    pub truck_bias_kpa: f64,
    pub truck_release_kpa: f64,
    pub truck_runs: u32,
    /// An empty or loaded run with fewer moving samples gives no static bias.
    pub truck_min_run_samples: u32,
    /// A strut reading the same value for this many samples in a row while another strut's reading
    /// changes is stuck.
    pub stuck_samples: u32,
    /// A single sample this far from both its neighbours (which agree within half of it) is a spike, kPa.
    pub spike_kpa: f64,
    /// A gap in a moving truck's samples from `dropout_min_s` to `dropout_max_s` is a dropout.
    pub dropout_min_s: f64,
    pub dropout_max_s: f64,
    /// ... and where the truck's positions either side are at least this far apart, m (a truck standing
    /// to load or dump logs nothing: VIMS samples by distance travelled).
    pub dropout_min_distance_m: f64,
    /// ... or where the truck was this fast or faster at either end, km/h: too fast to stop from, or to
    /// start to, within one logging step (a truck back where it was after a trip to the dump).
    pub dropout_through_kmh: f64,
    /// A sensor incident closes after this long without a new finding of its kind on its strut.
    pub sensor_quiet_h: f64,
    /// Spikes on one strut before its incident is a warning (fewer: info).
    pub spikes_for_warning: u32,
    /// An open incident that keeps gaining evidence is written again at most this often (data time).
    pub update_interval_min: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Validation {
    pub max_speed_kmh: f64,
    pub max_payload_factor: f64,
    pub max_strut_kpa: f64,
    /// A sample further ahead of its truck's previous one than this is rejected (`time_jump`) until
    /// three in a row agree with each other; seconds.
    pub max_forward_jump_s: f64,
    /// Service meter readings above this are impossible, hours (a truck's whole life is under 200,000).
    pub max_service_hours: f64,
    /// Grid coordinates (x, y, z) beyond ± this are impossible, metres (UTM northings stay under 10^7).
    pub max_grid_coordinate_m: f64,
    /// Sample times outside these years (UTC) are impossible: a clock reset to year 0, or a date typo.
    pub earliest_year: i16,
    pub latest_year: i16,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PressureUnit {
    Kpa,
    Psi,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SpeedUnit {
    Kmh,
    Mph,
    Mps,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PayloadUnit {
    Tonne,
    ShortTon,
}

/// kPa per psi (exact from 1 lbf/in^2 = 6,894.757... Pa).
pub const KPA_PER_PSI: f64 = 6.894_757_293_168;
/// Tonnes per US short ton (2,000 lb x 0.45359237 kg).
pub const TONNE_PER_SHORT_TON: f64 = 0.907_184_74;
/// Metres per second per mile per hour.
pub const MPS_PER_MPH: f64 = 0.447_04;
/// Metres per second per km/h.
pub const MPS_PER_KMH: f64 = 1.0 / 3.6;

impl PressureUnit {
    pub fn to_kpa(self) -> f64 {
        match self {
            PressureUnit::Kpa => 1.0,
            PressureUnit::Psi => KPA_PER_PSI,
        }
    }
}

impl SpeedUnit {
    pub fn to_mps(self) -> f64 {
        match self {
            SpeedUnit::Kmh => MPS_PER_KMH,
            SpeedUnit::Mph => MPS_PER_MPH,
            SpeedUnit::Mps => 1.0,
        }
    }
}

impl PayloadUnit {
    pub fn to_tonne(self) -> f64 {
        match self {
            PayloadUnit::Tonne => 1.0,
            PayloadUnit::ShortTon => TONNE_PER_SHORT_TON,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LogFormat {
    pub pressure_unit: PressureUnit,
    pub speed_unit: SpeedUnit,
    pub payload_unit: PayloadUnit,
    pub loaded_values: Vec<String>,
    pub empty_values: Vec<String>,
    pub delimiter: String,
    /// Longest row read whole, bytes; a longer one is rejected (`record_too_long`) with its first bytes
    /// kept, and reading goes on at the next line end, so memory stays bounded on any input.
    pub max_record_bytes: usize,
    /// Rejected rows a replay keeps in rejected.csv; beyond it they are counted only.
    pub max_rejected_rows: u64,
    pub columns: Columns,
}

/// Header names of the log's columns; "" marks an optional column as absent.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Columns {
    pub site: String,
    pub timestamp: String,
    pub equipment: String,
    pub service_hours: String,
    pub payload_status: String,
    pub speed: String,
    pub gear: String,
    pub payload: String,
    pub lf: String,
    pub rf: String,
    pub lr: String,
    pub rr: String,
    pub x: String,
    pub y: String,
    pub z: String,
    pub lat: String,
    pub lon: String,
}

/// The most trucks a fleet may have: each analyzer keeps state per truck (some 35 kB a truck).
pub const MAX_FLEET: usize = 5000;
/// The most layers of a road section, and their greatest depth together: the models mesh them.
pub const MAX_ROAD_LAYERS: usize = 8;
pub const MAX_ROAD_DEPTH_M: f64 = 30.0;

impl Columns {
    /// Each column's key under `log.columns` and the header name it maps ("" for an absent optional one).
    pub fn keyed(&self) -> [(&'static str, &String); 17] {
        [
            ("site", &self.site),
            ("timestamp", &self.timestamp),
            ("equipment", &self.equipment),
            ("service_hours", &self.service_hours),
            ("payload_status", &self.payload_status),
            ("speed", &self.speed),
            ("gear", &self.gear),
            ("payload", &self.payload),
            ("lf", &self.lf),
            ("rf", &self.rf),
            ("lr", &self.lr),
            ("rr", &self.rr),
            ("x", &self.x),
            ("y", &self.y),
            ("z", &self.z),
            ("lat", &self.lat),
            ("lon", &self.lon),
        ]
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Recording {
    pub enabled: bool,
    pub zstd_level: i32,
    /// How the recording's messages are encoded (docs/OUTPUTS.md `recording.mcap`).
    pub encoding: RecordingEncoding,
}

/// The message encoding of recording.mcap.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RecordingEncoding {
    /// Protobuf with the schemas (FileDescriptorSets) embedded: alerts as `foxglove.Log`, samples as
    /// `haulmon.StrutSample` at full precision. About half the JSON's cost to write, 5 % larger
    /// (docs/OUTPUTS.md).
    Protobuf,
    /// JSON messages with JSON Schemas, as before protobuf became the default.
    Json,
}

/// Where the fixed model runs' results are kept between runs (docs/CONFIG.md `[calibration_cache]`): the
/// roughness calibrations, the finite-element surrogate tables and the unit strains.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CalibrationCacheConfig {
    /// false = every run builds its calibrations again.
    pub enabled: bool,
    /// The cache folder; "" = `{live.out_dir}/calibrations` for `haulmon run`, and for every other command
    /// `$XDG_CACHE_HOME/haulmon/calibrations` (else `$HOME/.cache/haulmon/calibrations`).
    pub dir: String,
}

/// Live ingest: `haulmon run` and `haulmon publish` (docs/CONFIG.md `[live]`, docs/LIVE.md).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Live {
    /// The daemon's folder: journal, alerts.jsonl, rejected.csv, recordings, counters.
    pub out_dir: String,
    /// First part of every iceoryx2 service name: `{prefix}/{site_id}/samples`, ...
    pub service_prefix: String,
    /// iceoryx2 config file; "" = iceoryx2's defaults (and its global config file, if any).
    pub iceoryx2_config: String,
    /// Batches a subscriber can hold before a publisher must wait (or, if it gave up, drops).
    pub subscriber_buffer_batches: usize,
    /// Largest batch a publisher may send, samples.
    pub max_batch_samples: usize,
    pub max_publishers: usize,
    /// Prometheus metrics address; port 0 picks a free one (written to `metrics.addr`); "" = off.
    pub metrics_addr: String,
    /// Serve the metrics on an address other than loopback (the network can read them): an explicit
    /// opt-in, as the feed's token is for the feed.
    pub metrics_allow_remote: bool,
    /// How often the daemon looks for dead nodes, syncs the journal and alerts to disk.
    pub housekeeping_interval_ms: u64,
    /// How long `haulmon publish` waits for a full subscriber buffer before dropping that batch for it.
    pub publish_block_timeout_s: f64,
    /// Samples `haulmon publish` keeps, in memory, until the daemon confirms them journaled, to send
    /// again after a daemon restart or a full buffer; 0 = keep none (a drop is then a loss, counted).
    pub publisher_spool_samples: usize,
    /// The daemon starts a new recording file this often (each one finished and indexed); 0 = never.
    pub recording_rotate_minutes: u64,
    /// MCAP chunk size of the daemon's recordings: at most this much is lost when it is killed.
    pub recording_chunk_kib: u64,
    /// The daemon deletes its recordings last written more than this many days ago; 0 = keeps all.
    pub recording_keep_days: f64,
    /// The daemon rewrites summary.json and the segment reports (and updates `--orders`) this often;
    /// 0 = only at shutdown.
    pub report_interval_minutes: f64,
    /// The daemon snapshots its whole analysis state, and starts a new journal file, once the journal
    /// holds this many samples since the last snapshot; 0 = never by count.
    pub snapshot_every_samples: u64,
    /// ... and at least this often while samples arrive, minutes; 0 = never by time.
    pub snapshot_interval_minutes: f64,
    /// Journal files a snapshot covers are kept this many days (a changed config rebuilds from them),
    /// then deleted; those the previous snapshot still needs are kept in any case.
    pub journal_keep_days: f64,
    /// The daemon's alerts.jsonl, rejected.csv and ingest_gaps.jsonl start a new file (the old one
    /// renamed to its next numbered part) at each new UTC day and once past this many MB.
    pub log_rotate_mb: f64,
    /// Rotated parts of those logs last written more than this many days ago are deleted; 0 = keep all.
    pub log_keep_days: f64,
    /// Publishers the daemon keeps state for (sequence, receipts, trucks); a new one past this takes the
    /// place of one idle for `publisher_forget_hours`, or is refused.
    pub max_known_publishers: usize,
    /// Hours a publisher must have sent nothing before its place can go to a new one.
    pub publisher_forget_hours: f64,
}

/// The grader feed: the HTTP API, Server-Sent Events and dashboard that `haulmon run` serves itself and
/// `haulmon serve` serves for a replay folder (docs/CONFIG.md `[feed]`, docs/FEED.md).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Feed {
    /// Address the daemon serves the feed on; port 0 picks a free one (written to `feed.addr`); "" = the
    /// daemon serves no feed.
    pub bind: String,
    /// Required of every request when not empty, and when `bind` is not loopback. The environment
    /// variable HAULMON_FEED_TOKEN overrides it, so the secret can stay out of the file.
    pub token: String,
    /// Host names (with port, as a browser sends them in `Host`) the feed answers to besides IP
    /// addresses and `localhost`: the name a reverse proxy or the mine's DNS gives it. Any other `Host`
    /// is refused, which stops DNS-rebinding pages.
    pub hosts: Vec<String>,
    /// Open connections at most; one more is answered 503 and closed.
    pub max_connections: usize,
    /// Open event streams (`/api/events`) at most; one more is answered 503.
    pub max_event_streams: usize,
    /// A client has this long to send a request's head (and, idle, the next one) before it is closed.
    pub header_timeout_s: f64,
    /// A client has this long to send a request's body.
    pub body_timeout_s: f64,
    /// Each write to a client may wait this long for it to read; then the connection is closed (an
    /// event stream too: the limit is per write, not per response).
    pub write_timeout_s: f64,
    /// Requests a client may send ahead of the answer it waits for (HTTP/1.1 pipelining); the answer
    /// to the last one closes the connection.
    pub max_pipelined: usize,
    /// Request head (request line and headers) at most, bytes; more is answered 431.
    pub max_header_bytes: usize,
    /// Headers per request at most; more is answered 431.
    pub max_headers: usize,
    /// Request target (path and query) at most, bytes; longer is answered 414.
    pub max_url_bytes: usize,
    /// Request body at most, bytes; more (or a larger Content-Length) is answered 413.
    pub max_body_bytes: usize,
    /// Events kept for clients that reconnect with `Last-Event-ID`.
    pub event_history: usize,
    /// The units the dashboard shows pressures and masses in: the log's (`log`: psi and short tons
    /// where its pressures are in psi, else kPa and tonnes), `si` (kPa, t) or `us` (psi, short tons).
    pub units: DisplayUnits,
}

/// `feed.units`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum DisplayUnits {
    Log,
    Si,
    Us,
}

impl Config {
    /// `feed.units` resolved: `si` or `us` (`log` by the log's pressure unit).
    pub fn display_units(&self) -> DisplayUnits {
        match (self.feed.units, self.log.pressure_unit) {
            (DisplayUnits::Log, PressureUnit::Psi) => DisplayUnits::Us,
            (DisplayUnits::Log, PressureUnit::Kpa) => DisplayUnits::Si,
            (u, _) => u,
        }
    }
}

/// Haul-road segments (docs/CONFIG.md `[segments]`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Segments {
    pub enabled: bool,
    pub site: String,
    pub max_distance_m: f64,
    /// A truck stays on the road it is on while that road's segment is at most this much farther than
    /// the nearest other road's (m), so that GNSS noise at a junction does not hop it across roads.
    pub switch_margin_m: f64,
    /// A truck whose moving samples match no road more often than this share gets a warning (the site
    /// file is not this log's mine, or positions are missing); 1 = never.
    pub max_unmatched_share: f64,
    pub window_h: f64,
    pub grading_g_n0_m3: f64,
    /// Structural damage: transfer function N = (k / ε)^b on the subgrade-top strain (µε).
    pub transfer_k_microstrain: f64,
    pub transfer_exponent: f64,
    /// Centre distance of the rear dual tires in tire widths (dynamics `tire_width_m`).
    pub dual_spacing_tire_widths: f64,
    /// Tire loads (kN) of the finite-element Mohr-Coulomb surrogate runs per road section; empty = off.
    pub fe_surrogate_loads_kn: Vec<f64>,
    /// Work orders (`replay --orders`, the daemon): the opening level is this x `grading_g_n0_m3`;
    /// verify a grading on this many passes; it worked if G(n0) fell to this share of its value at
    /// opening.
    pub work_order_priority: f64,
    pub verify_passes: u64,
    pub verify_fraction: f64,
    /// The opening rule (docs/SEGMENTS.md "Work orders"): the G(n0) estimate over the segment's last
    /// `work_order_window_passes` passes, once it has `work_order_min_passes`, opens an order when its
    /// one-sided lower confidence bound (level `work_order_confidence`) reaches `work_order_priority` x
    /// `grading_g_n0_m3`; the segment is judged again only after its upper bound fell below
    /// `work_order_rearm_fraction` of that level.
    pub work_order_min_passes: u64,
    pub work_order_window_passes: u64,
    pub work_order_confidence: f64,
    pub work_order_rearm_fraction: f64,
    /// Passes are judged in the order of their end, once no truck still sending can end one earlier: a
    /// truck that sent nothing while the other trucks sent this many samples each no longer holds them
    /// back.
    pub work_order_silent_samples: u64,
    /// Equipment id -> route name, for trucks whose logs have no position: their samples are placed on
    /// the route by distance travelled (speed x time) from the loading point.
    pub truck_routes: BTreeMap<String, String>,
}

/// The road network learned from the trucks' positions (docs/CONFIG.md `[roads]`, docs/ROADS.md).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Roads {
    /// Grid cell of the trace density, m.
    pub cell_m: f64,
    /// Samples slower than this are not traces (parked, queueing, loading, dumping), km/h.
    pub min_speed_kmh: f64,
    /// Consecutive samples farther apart than this, or further apart in time, are not joined.
    pub max_step_m: f64,
    pub max_gap_s: f64,
    /// A cell is road where the smoothed density reaches this many traversals.
    pub min_traversals: f64,
    /// Standard deviation of the Gaussian smoothing, m.
    pub blur_m: f64,
    /// Dead-end branches shorter than this are noise, m.
    pub spur_m: f64,
    /// Half a road's width: how far across it its centre line is looked for, m.
    pub half_width_m: f64,
    /// A previous road is still driven where the learned network passes within this, m.
    pub match_m: f64,
    /// A kept road's centre line is replaced when it moved on average more than this, m.
    pub move_m: f64,
    /// A previous road is kept when this share of it is still driven, else retired.
    pub keep_share: f64,
    /// Learned road that no previous road explains becomes a new road from this length, m.
    pub min_new_road_m: f64,
    /// A road of this mean grade end to end or more is a ramp.
    pub ramp_grade: f64,
    /// Payload flips within this of an area's centre belong to it, m.
    pub area_join_m: f64,
    /// An area needs at least this many payload flips.
    pub min_area_events: usize,
    /// `segments.site = "learn"` learns again every this many days of log time; 0 = once.
    pub relearn_days: f64,
    /// The daemon without a network yet tries the traces so far every this many hours of log time.
    pub first_learn_hours: f64,
    /// A window of traces spanning fewer hours of log time, or holding fewer moving samples with a
    /// position, is too thin to judge the network by: the network before it stays as it was.
    pub min_window_hours: f64,
    pub min_window_samples: u64,
}

impl Default for Roads {
    fn default() -> Self {
        Config::default().roads
    }
}

/// Strut-pressure residuals against MLR predictors (docs/CONFIG.md `[mlr]`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Mlr {
    pub enabled: bool,
    pub gears: Vec<i8>,
    pub smoothing_s: f64,
    pub alert_k: f64,
    pub release_k: f64,
    pub min_alert_duration_s: f64,
    pub max_gap_s: f64,
    pub predictors: Vec<haulmon_models::predictor::Predictor>,
}

/// Frame fatigue from rainflow-counted rack, pitch and roll (docs/CONFIG.md `[frame_fatigue]`,
/// docs/OUTPUTS.md "Frame fatigue"). Miner damage on a Basquin S-N curve in kPa of the torsion metrics:
/// a relative index unless the curve is calibrated for the frame (1.0 is not a cracked frame).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FrameFatigue {
    pub enabled: bool,
    /// m of N = reference_cycles x (reference_range_kpa / S)^m (3: welded steel, IIW / Eurocode 3 FAT).
    pub slope_m: f64,
    /// The range of rack, pitch or roll (kPa) at which the curve gives `reference_cycles`.
    pub reference_range_kpa: f64,
    pub reference_cycles: f64,
    /// Rainflow hysteresis gate, kPa: smaller reversals make no cycles.
    pub min_range_kpa: f64,
    /// Segments with fewer passes are not ranked by damage per pass.
    pub min_passes: u64,
}

impl FrameFatigue {
    fn validate(&self, bad: &dyn Fn(&str, String) -> ConfigError) -> Result<(), ConfigError> {
        for (key, v) in [
            ("frame_fatigue.slope_m", self.slope_m),
            (
                "frame_fatigue.reference_range_kpa",
                self.reference_range_kpa,
            ),
            ("frame_fatigue.reference_cycles", self.reference_cycles),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key, format!("must be a positive number, got {v}")));
            }
        }
        // Within what an S-N curve of a frame can be, so that damage neither underflows to 0 nor
        // overflows to inf for the ranges a strut can make (found from outside: 1e300 gave no damage
        // at all, 0.002 kPa with a slope of 20 gave inf).
        if !(100.0..=1_000_000.0).contains(&self.reference_range_kpa) {
            return Err(bad(
                "frame_fatigue.reference_range_kpa",
                format!(
                    "must be 100 to 1000000 kPa, got {}",
                    self.reference_range_kpa
                ),
            ));
        }
        if !(1e3..=1e12).contains(&self.reference_cycles) {
            return Err(bad(
                "frame_fatigue.reference_cycles",
                format!("must be 1e3 to 1e12, got {}", self.reference_cycles),
            ));
        }
        if !(1.0..=20.0).contains(&self.slope_m) {
            return Err(bad(
                "frame_fatigue.slope_m",
                format!(
                    "must be 1 to 20 (3 for welded steel, 5 past the knee), got {}",
                    self.slope_m
                ),
            ));
        }
        if !(self.min_range_kpa.is_finite() && self.min_range_kpa >= 0.0) {
            return Err(bad(
                "frame_fatigue.min_range_kpa",
                format!(
                    "must be zero or a positive number, got {}",
                    self.min_range_kpa
                ),
            ));
        }
        if self.min_range_kpa >= self.reference_range_kpa {
            return Err(bad(
                "frame_fatigue.min_range_kpa",
                format!(
                    "must be below frame_fatigue.reference_range_kpa ({}), got {}",
                    self.reference_range_kpa, self.min_range_kpa
                ),
            ));
        }
        if !(1..=1_000_000).contains(&self.min_passes) {
            return Err(bad(
                "frame_fatigue.min_passes",
                format!("must be 1 to 1000000, got {}", self.min_passes),
            ));
        }
        Ok(())
    }
}

impl Default for Config {
    fn default() -> Self {
        Config::from_toml_str(DEFAULT_TOML, "built-in default")
            .expect("the compiled-in default config is valid (checked by a unit test)")
    }
}

impl Config {
    /// Load a config file, or the built-in default when `path` is `None`.
    pub fn load(path: Option<&Path>) -> Result<Config, ConfigError> {
        match path {
            None => Ok(Config::default()),
            Some(p) => {
                let text =
                    crate::side_file::read_to_string(p).map_err(|source| ConfigError::Read {
                        path: p.display().to_string(),
                        source,
                    })?;
                Config::from_toml_str(&text, &p.display().to_string())
            }
        }
    }

    /// Parse a TOML document laid over the defaults: tables merge key by key, every other value replaces
    /// the default. `fleet` and `truck_models` entries add to (or replace entries of) the defaults' tables,
    /// except that a user `fleet` table replaces the default fleet whole, since a mine's fleet is its own.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let parse_err = |e: toml::de::Error| ConfigError::Parse {
            origin: origin.to_string(),
            message: toml_message(&e),
        };
        let user: toml::Table = toml::from_str(text).map_err(parse_err)?;
        let mut merged: toml::Table =
            toml::from_str(DEFAULT_TOML).expect("default config is valid TOML");
        if user.contains_key("fleet") {
            merged.remove("fleet");
        }
        merge_tables(&mut merged, user);
        let config: Config = toml::Value::Table(merged).try_into().map_err(parse_err)?;
        config.validate(origin)?;
        Ok(config)
    }

    /// The configuration as TOML (for `config print-default` of a merged file and for records).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config serialises to TOML")
    }
}

/// Read a predictor file (`haulmon fit --out`): TOML with `[[predictors]]` tables, each checked.
pub fn load_predictor_file(
    path: &Path,
) -> Result<Vec<haulmon_models::predictor::Predictor>, ConfigError> {
    let origin = path.display().to_string();
    let text = crate::side_file::read_to_string(path).map_err(|source| ConfigError::ReadFile {
        what: "predictor file",
        path: origin.clone(),
        source,
    })?;
    parse_predictor_file(&text, &origin)
}

/// The predictors of a predictor file's text, each checked; `origin` names it in errors.
pub fn parse_predictor_file(
    text: &str,
    origin: &str,
) -> Result<Vec<haulmon_models::predictor::Predictor>, ConfigError> {
    let origin = origin.to_string();
    let file: haulmon_models::predictor::PredictorFile =
        toml::from_str(text).map_err(|e| ConfigError::FileParse {
            what: "predictor file",
            origin: origin.clone(),
            message: toml_message(&e),
        })?;
    for (i, p) in file.predictors.iter().enumerate() {
        p.check().map_err(|e| ConfigError::FileInvalid {
            what: "predictor file",
            origin: origin.clone(),
            key: format!("predictors[{i}]"),
            message: e.to_string(),
        })?;
    }
    Ok(file.predictors)
}

/// A TOML error on one line, its numbers short (serde's text quotes a 1e300 given for an integer key
/// with all its 301 digits: found from outside on #37).
fn toml_message(e: &toml::de::Error) -> String {
    crate::text::short_numbers(&e.to_string().trim_end().replace('\n', " "))
}

/// Lay `user` over `base`: nested tables merge, other values replace.
fn merge_tables(base: &mut toml::Table, user: toml::Table) {
    for (key, value) in user {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(u)) => merge_tables(b, u),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

/// A name the config does not define, looked up for a model run.
#[derive(Debug, thiserror::Error)]
pub enum LookupError {
    #[error("unknown truck model `{0}`")]
    TruckModel(String),
    #[error("truck model `{0}` has no [dynamics.{0}] data for the multibody model")]
    Dynamics(String),
    #[error("unknown road section `{0}`")]
    RoadSection(String),
}

impl Config {
    /// The strut-force response library of one truck model on one road section (a multibody run per
    /// speed band; see `mbd::response`).
    pub fn response_library(
        &self,
        model: &str,
        section: &str,
        seed: u64,
    ) -> Result<Response, LookupError> {
        let truck = self
            .truck_models
            .get(model)
            .ok_or_else(|| LookupError::TruckModel(model.to_string()))?;
        let d = self
            .dynamics
            .get(model)
            .ok_or_else(|| LookupError::Dynamics(model.to_string()))?;
        let road = self
            .road_sections
            .get(section)
            .ok_or_else(|| LookupError::RoadSection(section.to_string()))?;
        Ok(Response::build(truck, d, road, 1500.0, seed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_parses_and_validates() {
        let c = Config::default();
        assert_eq!(c.thresholds.torsion_kpa, 8500.0);
        assert_eq!(c.truck_models["793C"].front_strut_area_m2, 0.126);
        assert_eq!(c.fleet.len(), 15);
    }

    #[test]
    fn unknown_key_is_rejected_with_its_name() {
        let err =
            Config::from_toml_str("[thresholds]\ntorsion_kpaa = 1.0\n", "t.toml").unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("t.toml") && msg.contains("torsion_kpaa"),
            "{msg}"
        );
    }

    #[test]
    fn partial_file_merges_over_defaults() {
        let c = Config::from_toml_str("[thresholds]\ntorsion_kpa = 9000.0\n", "t").unwrap();
        assert_eq!(c.thresholds.torsion_kpa, 9000.0);
        assert_eq!(c.thresholds.rough_road_dynamic_kpa, 3447.38);
    }

    #[test]
    fn user_fleet_replaces_default_fleet_and_models_are_checked() {
        let c = Config::from_toml_str("[fleet]\nX1 = \"797F\"\n", "t").unwrap();
        assert_eq!(c.fleet.len(), 1);
        let err = Config::from_toml_str("[fleet]\nX1 = \"999Z\"\n", "t").unwrap_err();
        assert!(err.to_string().contains("fleet.X1"), "{err}");
    }

    /// Site and equipment ids become part of every alert and incident id and of the feed's paths: the
    /// feed refuses a record whose id holds a slash or a hidden character, so the config does too (any
    /// script stays fine). Before, `site_id = "K/UC"` or a fleet id with U+202E were taken, and every
    /// incident record of such a site was refused by the feed.
    #[test]
    fn site_and_equipment_ids_that_would_break_record_ids_are_refused() {
        assert!(Config::from_toml_str("[fleet]\n\"CAMIÓN1\" = \"793B\"\n", "t").is_ok());
        for (text, key) in [
            ("site_id = \"K/UC\"\n", "site_id"),
            ("site_id = \" KUC\"\n", "site_id"),
            ("[fleet]\n\"HT\u{202e}1\" = \"793B\"\n", "fleet.HT"),
            ("[fleet]\n\"a/b\" = \"793B\"\n", "fleet.a/b"),
        ] {
            let err = Config::from_toml_str(text, "t").unwrap_err().to_string();
            assert!(err.contains(key), "{text}: {err}");
        }
    }

    #[test]
    fn inconsistent_hysteresis_names_the_key() {
        let err =
            Config::from_toml_str("[thresholds]\ntorsion_release_kpa = 9000.0\n", "t").unwrap_err();
        assert!(
            err.to_string().contains("thresholds.torsion_release_kpa"),
            "{err}"
        );
    }

    #[test]
    fn bad_live_settings_name_the_key() {
        for (text, key) in [
            (
                "[live]\nmetrics_addr = \"localhost\"\n",
                "live.metrics_addr",
            ),
            (
                "[live]\nmetrics_addr = \"0.0.0.0:0\"\n",
                "live.metrics_allow_remote",
            ),
            (
                "[live]\nmetrics_addr = \"[::]:9187\"\n",
                "live.metrics_allow_remote",
            ),
            // A blank token is no token (found from outside: `config check` said ok, run refused it).
            (
                "[feed]\nbind = \"0.0.0.0:0\"\ntoken = \"  \"\n",
                "feed.bind",
            ),
            (
                "[feed]\nbind = \"0.0.0.0:0\"\ntoken = \"\\u00a0\\t\"\n",
                "feed.bind",
            ),
            (
                "[live]\nsubscriber_buffer_batches = 0\n",
                "live.subscriber_buffer_batches",
            ),
            (
                "[live]\npublish_block_timeout_s = -1.0\n",
                "live.publish_block_timeout_s",
            ),
            (
                "[validation]\nearliest_year = 2300\n",
                "validation.earliest_year",
            ),
            (
                "[validation]\nmax_service_hours = 0.0\n",
                "validation.max_service_hours",
            ),
            ("[log]\nmax_record_bytes = 10\n", "log.max_record_bytes"),
            // #16 item 6: configs that `config check` passed at 8111aae and that cannot work.
            ("[log]\ndelimiter = \"\\n\"\n", "log.delimiter"),
            ("[log]\ndelimiter = '\"'\n", "log.delimiter"),
            (
                "[log.columns]\nspeed = \"payload\"\n",
                "log.columns.payload",
            ),
            ("[mlr]\ngears = [100, -100]\n", "mlr.gears"),
            (
                "[live]\npublisher_spool_samples = 1000000000\n",
                "live.publisher_spool_samples",
            ),
            (
                "[live]\nrecording_chunk_kib = 0\n",
                "live.recording_chunk_kib",
            ),
            ("[recording]\nzstd_level = 0\n", "recording.zstd_level"),
            ("[recording]\nzstd_level = -51\n", "recording.zstd_level"),
            ("[recording]\nzstd_level = 23\n", "recording.zstd_level"),
            ("[live]\nlog_rotate_mb = 0.0\n", "live.log_rotate_mb"),
            ("[live]\nlog_keep_days = -1.0\n", "live.log_keep_days"),
            (
                "[live]\nmax_known_publishers = 4\n",
                "live.max_known_publishers",
            ),
            (
                "[live]\npublisher_forget_hours = nan\n",
                "live.publisher_forget_hours",
            ),
            ("[feed]\nwrite_timeout_s = 0.0\n", "feed.write_timeout_s"),
            ("[feed]\nwrite_timeout_s = inf\n", "feed.write_timeout_s"),
            ("[feed]\nmax_pipelined = 0\n", "feed.max_pipelined"),
        ] {
            let err = Config::from_toml_str(text, "t").unwrap_err();
            assert!(err.to_string().contains(key), "{text}: {err}");
        }
        // Off and any-port are valid.
        Config::from_toml_str("[live]\nmetrics_addr = \"\"\n", "t").unwrap();
        Config::from_toml_str("[live]\nmetrics_addr = \"127.0.0.1:0\"\n", "t").unwrap();
        // Off loopback with the explicit opt-in.
        Config::from_toml_str(
            "[live]\nmetrics_addr = \"0.0.0.0:9187\"\nmetrics_allow_remote = true\n",
            "t",
        )
        .unwrap();
    }

    #[test]
    fn bad_time_zone_is_rejected() {
        let err = Config::from_toml_str("time_zone = \"Mars/Olympus\"\n", "t").unwrap_err();
        assert!(err.to_string().contains("time_zone"), "{err}");
    }

    #[test]
    fn printed_default_round_trips() {
        let c = Config::default();
        let again = Config::from_toml_str(&c.to_toml(), "round trip").unwrap();
        assert_eq!(c, again);
    }

    /// #16 item 6: a predictor for a truck model the config does not have, or with a NaN or infinite
    /// coefficient, passed `config check` at 8111aae and then never alerted.
    #[test]
    fn predictors_must_be_usable() {
        let key_of = |c: &Config| match c.validate("test") {
            Err(ConfigError::Invalid { key, .. }) => key,
            other => panic!("{other:?}"),
        };
        let mut c = Config::default();
        c.mlr.predictors[0].truck_model = "797Z".into();
        assert_eq!(key_of(&c), "mlr.predictors[0]");
        for poison in [f64::NAN, f64::INFINITY] {
            let mut c = Config::default();
            c.mlr.predictors[1].terms[0].estimate = poison;
            assert_eq!(key_of(&c), "mlr.predictors[1]");
            let mut c = Config::default();
            c.mlr.predictors[2].intercept = poison;
            assert_eq!(key_of(&c), "mlr.predictors[2]");
        }
        assert!(Config::default().validate("test").is_ok());
    }

    #[test]
    fn bad_frame_fatigue_keys_name_the_key() {
        let key_of = |text: &str| match Config::from_toml_str(text, "t") {
            Err(ConfigError::Invalid { key, .. }) => key,
            other => panic!("{text}: {other:?}"),
        };
        let d = Config::default().frame_fatigue;
        assert!(d.enabled);
        assert_eq!(
            (d.slope_m, d.reference_range_kpa, d.reference_cycles),
            (3.0, 17_000.0, 2e6)
        );
        assert_eq!((d.min_range_kpa, d.min_passes), (2000.0, 20));
        for (text, key) in [
            ("slope_m = 0.0", "frame_fatigue.slope_m"),
            ("slope_m = 25.0", "frame_fatigue.slope_m"),
            ("slope_m = nan", "frame_fatigue.slope_m"),
            (
                "reference_range_kpa = -1.0",
                "frame_fatigue.reference_range_kpa",
            ),
            ("reference_cycles = inf", "frame_fatigue.reference_cycles"),
            ("min_range_kpa = -5.0", "frame_fatigue.min_range_kpa"),
            ("min_range_kpa = 20000.0", "frame_fatigue.min_range_kpa"),
            ("min_passes = 0", "frame_fatigue.min_passes"),
            // Found from outside: each was taken and gave damage 0, inf or NaN.
            (
                "reference_range_kpa = 1e300",
                "frame_fatigue.reference_range_kpa",
            ),
            (
                "reference_range_kpa = 0.002\nmin_range_kpa = 0.001",
                "frame_fatigue.reference_range_kpa",
            ),
            ("reference_cycles = 1e300", "frame_fatigue.reference_cycles"),
            ("reference_cycles = 0.5", "frame_fatigue.reference_cycles"),
        ] {
            assert_eq!(key_of(&format!("[frame_fatigue]\n{text}\n")), key, "{text}");
        }
        let ok = "[frame_fatigue]\nslope_m = 5.0\nmin_range_kpa = 0.0\nenabled = false\n";
        let c = Config::from_toml_str(ok, "t").unwrap();
        assert_eq!(
            (c.frame_fatigue.slope_m, c.frame_fatigue.enabled),
            (5.0, false)
        );
    }

    /// `[incidents]` values out of range name their key: not positive, not finite, beyond what still
    /// means something (found from outside: 1e300 was taken for the times and pressures, and
    /// `stuck_samples = 1` made 59,150 sensor incidents of the sample's 32,270 samples), counts out of
    /// 1..=100000, hysteresis the wrong way round.
    #[test]
    fn bad_incident_keys_name_the_key() {
        let key_of =
            |text: &str| match Config::from_toml_str(&format!("[incidents]\n{text}\n"), "t") {
                Err(ConfigError::Invalid { key, .. }) => key,
                other => panic!("{text}: {other:?}"),
            };
        for (text, key) in [
            ("road_window_h = 0.0", "incidents.road_window_h"),
            ("road_window_h = 1e300", "incidents.road_window_h"),
            ("road_quiet_h = inf", "incidents.road_quiet_h"),
            ("sensor_quiet_h = 721.0", "incidents.sensor_quiet_h"),
            (
                "update_interval_min = 1e300",
                "incidents.update_interval_min",
            ),
            ("spike_kpa = 1e300", "incidents.spike_kpa"),
            (
                "truck_bias_kpa = 1e300\ntruck_release_kpa = 1000.0",
                "incidents.truck_bias_kpa",
            ),
            ("dropout_max_s = 1e300", "incidents.dropout_max_s"),
            (
                "dropout_min_distance_m = nan",
                "incidents.dropout_min_distance_m",
            ),
            ("dropout_through_kmh = 0.0", "incidents.dropout_through_kmh"),
            (
                "dropout_through_kmh = 1e300",
                "incidents.dropout_through_kmh",
            ),
            ("stuck_samples = 1", "incidents.stuck_samples"),
            ("stuck_samples = 2", "incidents.stuck_samples"),
            ("road_min_trucks = 0", "incidents.road_min_trucks"),
            ("truck_release_kpa = 3000.0", "incidents.truck_release_kpa"),
        ] {
            assert_eq!(key_of(text), key, "{text}");
        }
        assert!(Config::from_toml_str(
            "[incidents]\nstuck_samples = 3\nroad_window_h = 720.0\n",
            "t"
        )
        .is_ok());
    }

    /// Seed Table 6.1: at the mean inputs each embedded predictor returns the reported mean strut pressure.
    /// JMP centres interactions on the means, so at the means only the intercept and main effects remain.
    /// Tolerance 2 % (the seed's coefficients are rounded; 793B's sh coefficient is printed as -0.02).
    #[test]
    fn embedded_predictors_reproduce_seed_table_6_1_means_within_2_percent() {
        let c = Config::default();
        assert_eq!(c.mlr.predictors.len(), 6);
        for p in &c.mlr.predictors {
            p.check().unwrap();
            let want = p
                .mean_sp_kpa
                .expect("embedded predictors carry Table 6.1 means");
            let got = p.predict(&p.mean_inputs());
            let rel = (got - want).abs() / want;
            assert!(
                rel < 0.02,
                "{} {}: {got:.1} vs {want:.1} kPa ({:.2} %)",
                p.truck_model,
                p.load_state,
                rel * 100.0
            );
        }
    }
}
