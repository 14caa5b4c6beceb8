//! Incidents: one item per cause — road, load, truck or sensor — over the analyzers' raw events, with
//! its evidence (docs/INCIDENTS.md). Raw events stay alerts; an incident opens, is updated as evidence
//! comes, and closes, and each change is one record of incidents.jsonl.
//!
//! Every input is judged in the order it became known (its sample time), findings first, so replay and
//! the daemon, whatever their batches, make the same incidents with the same ids. The rules
//! ([`rules`]) decide; the layer keeps the incidents and writes their records.

#[cfg(test)]
mod batch_tests;
pub mod record;
pub mod rules;
mod snapshot;
mod summary;

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use haulmon_core::config::Incidents;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::{LoadState, Position};
use haulmon_core::snapshot::{load_exactly, Reader, Snap, SnapError};

use crate::analyze::payload::ClosedCycle;
use crate::analyze::sensor_health::{SensorFault, SensorFinding};
use crate::analyze::static_bias::BiasRun;
use crate::analyze::{Event, EventKind};
pub use record::IncidentRecord;
use rules::{LoadRule, RoadRule, RoadTrack, TruckRule, TruckVerdict};
pub use summary::{IncidentSummary, OpenIncident};

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Cause {
    Road,
    Load,
    Truck,
    Sensor,
}

impl Cause {
    pub const ALL: [Cause; 4] = [Cause::Road, Cause::Load, Cause::Truck, Cause::Sensor];
    pub fn as_str(self) -> &'static str {
        match self {
            Cause::Road => "road",
            Cause::Load => "load",
            Cause::Truck => "truck",
            Cause::Sensor => "sensor",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Info,
    Warning,
    Critical,
}

impl Level {
    pub fn as_str(self) -> &'static str {
        match self {
            Level::Info => "info",
            Level::Warning => "warning",
            Level::Critical => "critical",
        }
    }
}

/// What an incident is about, within its cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Kind {
    RoughSegment,
    Overload,
    OffCentreLoad,
    StrutBias,
    Sensor(SensorFault),
}

impl Kind {
    pub fn cause(self) -> Cause {
        match self {
            Kind::RoughSegment => Cause::Road,
            Kind::Overload | Kind::OffCentreLoad => Cause::Load,
            Kind::StrutBias => Cause::Truck,
            Kind::Sensor(_) => Cause::Sensor,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::RoughSegment => "rough_segment",
            Kind::Overload => "overload",
            Kind::OffCentreLoad => "off_centre_load",
            Kind::StrutBias => "strut_bias",
            Kind::Sensor(f) => f.as_str(),
        }
    }
}

/// An incident's subject: the key of the one open incident it can have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Subject {
    pub kind: Kind,
    /// The truck (load, truck, sensor) or the segment (road).
    pub of: u32,
    /// The strut (stuck and spike sensor incidents), else 255.
    pub strut: u8,
}

/// The most alert ids, cycles and findings one record lists as new evidence (the rest are counted).
pub const EVIDENCE_PER_RECORD: usize = 20;

/// One cycle of a load incident.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleEvidence {
    pub start_ms: i64,
    pub end_ms: i64,
    pub payload_ratio: f64,
    pub mean_roll_kpa: f64,
    pub mean_pitch_kpa: f64,
}

/// An alert as evidence: what its id (alerts.jsonl) is made of, written out only into a record (most
/// events never are: formatting an id per event cost more than the rest of the layer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlertRef {
    pub truck: u32,
    pub kind: EventKind,
    pub start_ms: i64,
}

impl AlertRef {
    pub fn id(&self, site: &str, fleet: &Fleet) -> String {
        crate::sink::alerts::alert_id_of(site, fleet.name_of(self.truck), self.kind, self.start_ms)
    }
}

/// Evidence gained since the incident's last record.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NewEvidence {
    pub alerts: Vec<AlertRef>,
    pub cycles: Vec<CycleEvidence>,
    /// Findings (sensor) and runs (truck): their spans.
    pub spans: Vec<(i64, i64)>,
    /// Beyond [`EVIDENCE_PER_RECORD`] of each, only counted.
    pub more: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Incident {
    pub subject: Subject,
    /// The sample time it opened at (part of its id).
    pub opened_ms: i64,
    pub level: Level,
    /// Evidence from the first to the last, sample times.
    pub start_ms: i64,
    pub last_ms: i64,
    pub closed_ms: Option<i64>,
    pub trucks: BTreeSet<u32>,
    pub segments: BTreeSet<u32>,
    /// Member alerts by kind.
    pub alerts: BTreeMap<u8, u64>,
    pub cycles: u64,
    pub findings: u64,
    /// Kind-specific size: worst payload ratio, bias (kPa), spike (kPa), stuck samples, events in window.
    pub peak: f64,
    /// Records written so far (the next one's `seq`).
    pub records: u32,
    /// Sample time of its last record.
    pub written_ms: i64,
    pub new: NewEvidence,
    /// The rule's last word, for the reason (truck: rack and roll, kPa).
    pub detail: [f64; 2],
}

impl Incident {
    fn add_alert(&mut self, e: &PendingEvent) {
        *self.alerts.entry(e.kind as u8).or_default() += 1;
        self.trucks.insert(e.truck);
        if e.segment != u32::MAX {
            self.segments.insert(e.segment);
        }
        self.start_ms = self.start_ms.min(e.start_ms);
        self.last_ms = self.last_ms.max(e.end_ms);
        if self.new.alerts.len() < EVIDENCE_PER_RECORD {
            self.new.alerts.push(e.alert());
        } else {
            self.new.more += 1;
        }
    }

    pub fn alerts_total(&self) -> u64 {
        self.alerts.values().sum()
    }
}

/// An event waiting for, or given, its cause: what the layer keeps of it.
#[derive(Debug, Clone, PartialEq)]
pub struct PendingEvent {
    pub kind: EventKind,
    pub truck: u32,
    pub start_ms: i64,
    pub end_ms: i64,
    /// When it became known (the sample that closed it).
    pub known_ms: i64,
    pub load: LoadState,
    /// Its segment, u32::MAX off the network.
    pub segment: u32,
    pub critical: bool,
}

impl PendingEvent {
    fn alert(&self) -> AlertRef {
        AlertRef {
            truck: self.truck,
            kind: self.kind,
            start_ms: self.start_ms,
        }
    }
}

/// What the analyzers of one batch give the layer.
pub struct Inputs<'a> {
    pub events: &'a [Event],
    pub findings: &'a [SensorFinding],
    pub runs: &'a [BiasRun],
    pub cycles: &'a [ClosedCycle],
    /// The segment of a position (None off the network or with segments off).
    pub segment_of: &'a dyn Fn(&Position) -> Option<usize>,
    /// The latest sample time seen (the data clock): timers up to it fire.
    pub clock_ms: i64,
    /// Every truck's inputs known before this are in (the work-order rule's watermark,
    /// `analyze::segments`; i64::MAX with segments off): the layer judges inputs, of all trucks
    /// together, only below it, so that how the trucks' samples interleave (three publishers, a truck
    /// far ahead) changes nothing.
    pub watermark_ms: i64,
}

/// Counts for the summary.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tally {
    /// [cause] -> incidents opened.
    pub opened: [u64; 4],
    /// [cause] -> incidents closed.
    pub closed: [u64; 4],
    /// Items a dispatcher sees: incidents opened at warning or above, or raised to it from info.
    pub items: u64,
    /// Alerts each cause took in; alerts no cause explained (off the network, residuals of a sound truck).
    pub alerts_by_cause: [u64; 4],
    pub unattributed_alerts: u64,
}

#[derive(Debug, Clone, Default, PartialEq)]
struct TruckState {
    /// Torsion events of a loaded cycle still open: their cause waits for the cycle's verdict.
    pending: Vec<PendingEvent>,
    /// The last judged cycle, for events that close after it.
    last_cycle: Option<(i64, i64, bool, bool)>,
    /// [overload, off-centre] clean cycles in a row while its incident is open.
    clean: [u32; 2],
    /// The last empty runs' (rack, roll) medians.
    runs: VecDeque<[f64; 2]>,
    /// Recent sensor findings' spans, for the events they explain.
    faults: VecDeque<(i64, i64, Subject)>,
    /// Its input ended (and none came since).
    ended: bool,
}

pub struct IncidentLayer {
    site: String,
    road: RoadRule,
    load: LoadRule,
    truck: TruckRule,
    sensor_quiet_ms: i64,
    spikes_for_warning: u32,
    update_ms: i64,
    never_factor: f64,
    torsion_kpa: f64,
    open: BTreeMap<Subject, Incident>,
    tracks: BTreeMap<u32, RoadTrack>,
    trucks: Vec<TruckState>,
    tally: Tally,
    /// Records of the last batch, in the order made.
    records: Vec<IncidentRecord>,
    /// Names for the records: trucks, models and segments.
    names: record::Names,
    /// No road or sensor incident's quiet time runs out before this (a lower bound), ms.
    next_deadline: i64,
    /// Inputs not judged yet: known at or after the watermark of the batch that gave them.
    waiting: Vec<Waiting>,
    /// The last batch's data clock and watermark (for `finish`).
    clock_ms: i64,
    watermark_ms: i64,
    /// Incidents opened by the input being judged, whose opening record comes once it has added its
    /// evidence.
    just_opened: Vec<Subject>,
}

/// Most torsion events kept waiting for one truck's cycle verdict (a cycle that never closes releases
/// the oldest to the road).
const MAX_PENDING: usize = 4096;
/// Most recent sensor findings kept per truck to explain events.
const MAX_FAULTS: usize = 32;
/// A sensor finding explains events this close to it, ms (a sample either side).
const FAULT_MARGIN_MS: i64 = 3000;

/// An input waiting for the watermark; judged in the order (known time, rank: findings, runs, cycles,
/// events; truck; start).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Waiting {
    pub(crate) known_ms: i64,
    pub(crate) rank: u8,
    pub(crate) truck: u32,
    pub(crate) start_ms: i64,
    pub(crate) input: Input,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Input {
    Finding(SensorFinding),
    Run(BiasRun),
    Cycle(ClosedCycle),
    Event(PendingEvent),
    /// The truck's input ended (at its last sample).
    End,
}

impl Waiting {
    fn key(&self) -> (i64, u8, u32, i64) {
        (self.known_ms, self.rank, self.truck, self.start_ms)
    }
}

impl IncidentLayer {
    pub fn new(c: &haulmon_core::config::Config, site: &str, n_trucks: usize) -> IncidentLayer {
        let i: &Incidents = &c.incidents;
        IncidentLayer {
            site: site.to_string(),
            road: RoadRule::new(i),
            load: LoadRule {
                clean_cycles: i.load_clean_cycles,
            },
            truck: TruckRule::new(i),
            sensor_quiet_ms: (i.sensor_quiet_h * 3_600_000.0) as i64,
            spikes_for_warning: i.spikes_for_warning,
            update_ms: (i.update_interval_min * 60_000.0) as i64,
            never_factor: c.payload_policy.never_factor,
            torsion_kpa: c.thresholds.torsion_kpa,
            open: BTreeMap::new(),
            tracks: BTreeMap::new(),
            trucks: vec![TruckState::default(); n_trucks],
            tally: Tally::default(),
            records: Vec::new(),
            names: record::Names::default(),
            next_deadline: i64::MIN,
            waiting: Vec::new(),
            clock_ms: i64::MIN,
            watermark_ms: i64::MIN,
            just_opened: Vec::new(),
        }
    }

    /// Segment names (route and index) for the road records; without them a record names the segment
    /// by number only.
    pub fn set_segment_names(&mut self, names: Vec<(String, usize)>) {
        self.names.segments = names;
    }

    /// Judge one batch's inputs; the records they make are in [`IncidentLayer::take_records`].
    pub fn update(&mut self, inputs: Inputs<'_>, fleet: &Fleet) {
        let all = &mut self.waiting;
        let mut wait = |known_ms: i64, rank: u8, truck: u32, start_ms: i64, input: Input| {
            all.push(Waiting {
                known_ms,
                rank,
                truck,
                start_ms,
                input,
            })
        };
        for f in inputs.findings {
            wait(f.known_ms, 0, f.truck, f.start_ms, Input::Finding(*f));
        }
        for r in inputs.runs {
            wait(r.known_ms, 1, r.truck, r.start_ms, Input::Run(*r));
        }
        for c in inputs.cycles {
            wait(c.known_ms, 2, c.truck, c.start_ms, Input::Cycle(*c));
        }
        for e in inputs.events {
            let known = e.closed_ms.unwrap_or(e.end_ms);
            let segment = (inputs.segment_of)(&e.position).map_or(u32::MAX, |s| s as u32);
            let p = PendingEvent {
                kind: e.kind,
                truck: e.truck,
                start_ms: e.start_ms,
                end_ms: e.end_ms,
                known_ms: known,
                load: e.load,
                segment,
                critical: e.severity == crate::analyze::Severity::Critical,
            };
            wait(known, 3, e.truck, e.start_ms, Input::Event(p));
        }
        self.clock_ms = self.clock_ms.max(inputs.clock_ms);
        self.watermark_ms = self.watermark_ms.max(inputs.watermark_ms);
        self.judge_waiting(fleet);
    }

    /// Judge the waiting inputs known before the watermark, all trucks' together in time order; then
    /// the timers up to it (not past the data clock).
    fn judge_waiting(&mut self, fleet: &Fleet) {
        let bound = self.watermark_ms;
        self.waiting.sort_by_key(Waiting::key);
        let n = self.waiting.partition_point(|w| w.known_ms < bound);
        let ready: Vec<Waiting> = self.waiting.drain(..n).collect();
        for w in ready {
            self.expire(w.known_ms, fleet);
            if !matches!(w.input, Input::End) {
                // Input again after its end (a publisher started anew): it is sending.
                if let Some(t) = self.trucks.get_mut(w.truck as usize) {
                    t.ended = false;
                }
            }
            match w.input {
                Input::Finding(f) => self.on_finding(&f, fleet),
                Input::Run(r) => self.on_run(&r, fleet),
                Input::Cycle(c) => self.on_cycle(&c, fleet),
                Input::Event(e) => self.on_event(e, fleet),
                Input::End => self.on_end(w.truck, fleet),
            }
            self.write_opened(fleet);
        }
        // Every input known before the bound is judged: a quiet time that ran out before it has.
        self.expire(self.clock_ms.min(bound.saturating_sub(1)), fleet);
    }

    /// End of the input of the trucks `only` picks: events still waiting for a cycle verdict go to the
    /// road (their cycle was never judged).
    ///
    /// A truck's end is an input like the others, at its last sample (`last_ms`), judged in time order
    /// behind the watermark: where a truck's stream ends among the others' (a publisher that stops
    /// first) changes nothing.
    pub fn finish(
        &mut self,
        only: &dyn Fn(u32) -> bool,
        last_ms: &dyn Fn(u32) -> i64,
        fleet: &Fleet,
    ) {
        for t in 0..self.trucks.len() as u32 {
            if only(t) {
                self.waiting.push(Waiting {
                    known_ms: last_ms(t),
                    rank: 4,
                    truck: t,
                    start_ms: 0,
                    input: Input::End,
                });
            }
        }
        self.judge_waiting(fleet);
    }

    /// Events given and not judged yet: waiting for the watermark, or, loaded, for their cycle's verdict.
    pub fn events_waiting(&self) -> u64 {
        let waiting = self
            .waiting
            .iter()
            .filter(|w| matches!(w.input, Input::Event(_)))
            .count();
        let pending: usize = self.trucks.iter().map(|t| t.pending.len()).sum();
        (waiting + pending) as u64
    }

    /// The end of truck `t`'s input: events still waiting for a cycle verdict go to the road (their
    /// cycle was never judged), and what its incidents gained since their last record is written — a
    /// road incident's once every truck in it has ended.
    fn on_end(&mut self, t: u32, fleet: &Fleet) {
        self.trucks[t as usize].ended = true;
        let pending = std::mem::take(&mut self.trucks[t as usize].pending);
        for e in pending {
            self.road_evidence(e, fleet);
        }
        // A road incident those events opened gets its opening record first.
        self.write_opened(fleet);
        let trucks = &self.trucks;
        let subjects: Vec<Subject> = self
            .open
            .iter()
            .filter(|(s, i)| match s.kind.cause() {
                Cause::Road => {
                    i.trucks.contains(&t)
                        && i.trucks
                            .iter()
                            .all(|&u| trucks.get(u as usize).is_some_and(|x| x.ended))
                }
                _ => s.of == t,
            })
            .map(|(s, _)| *s)
            .collect();
        self.flush(subjects, fleet);
    }

    fn flush(&mut self, subjects: Vec<Subject>, fleet: &Fleet) {
        for s in subjects {
            if self.open[&s].has_new() {
                // Not before its previous record (written when evidence became known, after it began).
                let i = &self.open[&s];
                let at = i.last_ms.max(i.written_ms);
                self.write(s, record::Change::Updated, at, fleet);
            }
        }
    }

    /// The records made since the last call, in the order made.
    pub fn take_records(&mut self) -> Vec<IncidentRecord> {
        std::mem::take(&mut self.records)
    }

    pub fn tally(&self) -> &Tally {
        &self.tally
    }

    /// The open incidents, by subject.
    pub fn open_incidents(&self) -> impl Iterator<Item = &Incident> {
        self.open.values()
    }

    /// Close the road and sensor incidents whose quiet time ran out before `at_ms`.
    fn expire(&mut self, at_ms: i64, fleet: &Fleet) {
        // The earliest deadline is kept, so most inputs cost one comparison; it can only be early (an
        // incident's deadline moves later as evidence comes), which costs one look.
        if at_ms < self.next_deadline {
            return;
        }
        self.expire_due(at_ms, fleet);
        self.next_deadline = self
            .open
            .iter()
            .filter_map(|(s, i)| {
                self.quiet_of(s.kind.cause())
                    .map(|q| i.last_ms.saturating_add(q))
            })
            .min()
            .unwrap_or(i64::MAX);
    }

    fn quiet_of(&self, cause: Cause) -> Option<i64> {
        match cause {
            Cause::Road => Some(self.road.quiet_ms),
            Cause::Sensor => Some(self.sensor_quiet_ms),
            _ => None,
        }
    }

    fn expire_due(&mut self, at_ms: i64, fleet: &Fleet) {
        let due: Vec<(i64, Subject)> = self
            .open
            .iter()
            .filter_map(|(s, i)| {
                let quiet = match s.kind.cause() {
                    Cause::Road => self.road.quiet_ms,
                    Cause::Sensor => self.sensor_quiet_ms,
                    _ => return None,
                };
                let deadline = i.last_ms.saturating_add(quiet);
                (deadline <= at_ms).then_some((deadline, *s))
            })
            .collect();
        let mut due = due;
        due.sort();
        for (deadline, s) in due {
            self.close(s, deadline, fleet);
        }
    }

    fn on_finding(&mut self, f: &SensorFinding, fleet: &Fleet) {
        let kind = Kind::Sensor(f.fault);
        let subject = Subject {
            kind,
            of: f.truck,
            strut: f.strut.unwrap_or(255),
        };
        let level = match f.fault {
            SensorFault::Spike => Level::Info,
            _ => Level::Warning,
        };
        let opened = self.open_or_get(subject, f.known_ms, f.start_ms, level);
        let spikes_for_warning = self.spikes_for_warning as u64;
        let i = self.open.get_mut(&subject).expect("just opened");
        i.findings += 1;
        i.trucks.insert(f.truck);
        i.start_ms = i.start_ms.min(f.start_ms);
        i.last_ms = i.last_ms.max(f.end_ms);
        i.peak = i.peak.max(match f.fault {
            SensorFault::Spike => f.size_kpa,
            _ => f.samples as f64,
        });
        if i.new.spans.len() < EVIDENCE_PER_RECORD {
            i.new.spans.push((f.start_ms, f.end_ms));
        } else {
            i.new.more += 1;
        }
        let raise = f.fault == SensorFault::Spike
            && i.level == Level::Info
            && i.findings >= spikes_for_warning;
        let ts = &mut self.trucks[f.truck as usize];
        ts.faults.push_back((f.start_ms, f.end_ms, subject));
        while ts.faults.len() > MAX_FAULTS {
            ts.faults.pop_front();
        }
        if raise {
            self.raise(subject, Level::Warning);
        }
        if !opened {
            self.maybe_update(subject, f.known_ms, raise, fleet);
        }
    }

    fn on_run(&mut self, r: &BiasRun, fleet: &Fleet) {
        if r.load != LoadState::Empty {
            return;
        }
        // A run a sensor fault touched says nothing about the suspension.
        let ts = &self.trucks[r.truck as usize];
        if ts
            .faults
            .iter()
            .any(|f| f.0 <= r.end_ms + FAULT_MARGIN_MS && f.1 >= r.start_ms - FAULT_MARGIN_MS)
        {
            return;
        }
        let rack_roll = [r.median_kpa[0], r.median_kpa[2]];
        let verdict = self
            .truck
            .add(&mut self.trucks[r.truck as usize].runs, rack_roll);
        let subject = Subject {
            kind: Kind::StrutBias,
            of: r.truck,
            strut: 255,
        };
        let open = self.open.contains_key(&subject);
        match verdict {
            TruckVerdict::Biased { rack_kpa, roll_kpa } => {
                let worst = rack_kpa.abs().max(roll_kpa.abs());
                let level = if worst > 2.0 * self.truck.bias_kpa {
                    Level::Critical
                } else {
                    Level::Warning
                };
                let opened = self.open_or_get(subject, r.known_ms, r.start_ms, level);
                let i = self.open.get_mut(&subject).expect("open");
                i.detail = [rack_kpa, roll_kpa];
                i.peak = i.peak.max(worst);
                self.add_run(subject, r);
                if !opened {
                    let raise = level > self.open[&subject].level;
                    if raise {
                        self.raise(subject, level);
                    }
                    self.maybe_update(subject, r.known_ms, raise, fleet);
                }
            }
            TruckVerdict::Between { rack_kpa, roll_kpa } if open => {
                self.open.get_mut(&subject).expect("open").detail = [rack_kpa, roll_kpa];
                self.add_run(subject, r);
                self.maybe_update(subject, r.known_ms, false, fleet);
            }
            TruckVerdict::Within { rack_kpa, roll_kpa } if open => {
                self.open.get_mut(&subject).expect("open").detail = [rack_kpa, roll_kpa];
                self.add_run(subject, r);
                self.close(subject, r.known_ms, fleet);
            }
            _ => {}
        }
    }

    fn add_run(&mut self, subject: Subject, r: &BiasRun) {
        let i = self.open.get_mut(&subject).expect("open");
        i.findings += 1;
        i.last_ms = i.last_ms.max(r.end_ms);
        if i.new.spans.len() < EVIDENCE_PER_RECORD {
            i.new.spans.push((r.start_ms, r.end_ms));
        } else {
            i.new.more += 1;
        }
    }

    fn on_cycle(&mut self, c: &ClosedCycle, fleet: &Fleet) {
        let t = c.truck as usize;
        self.trucks[t].last_cycle = Some((c.start_ms, c.end_ms, c.overloaded, c.imbalanced));
        let truck_fault = self.open.contains_key(&Subject {
            kind: Kind::StrutBias,
            of: c.truck,
            strut: 255,
        });
        // A truck whose suspension is biased reads off-centre when it is not: its cycles' balance is the
        // truck's incident, not the load's.
        let flags = [
            (Kind::Overload, c.overloaded),
            (Kind::OffCentreLoad, c.imbalanced && !truck_fault),
        ];
        for (k, (kind, flagged)) in flags.into_iter().enumerate() {
            let subject = Subject {
                kind,
                of: c.truck,
                strut: 255,
            };
            if flagged {
                let level = match kind {
                    Kind::Overload if c.payload_ratio > self.never_factor => Level::Critical,
                    Kind::OffCentreLoad
                        if c.mean_roll_kpa.abs().max(c.mean_pitch_kpa.abs())
                            >= self.torsion_kpa =>
                    {
                        Level::Critical
                    }
                    _ => Level::Warning,
                };
                let opened = self.open_or_get(subject, c.known_ms, c.start_ms, level);
                self.trucks[t].clean[k] = 0;
                let i = self.open.get_mut(&subject).expect("open");
                i.cycles += 1;
                i.trucks.insert(c.truck);
                i.start_ms = i.start_ms.min(c.start_ms);
                i.last_ms = i.last_ms.max(c.end_ms);
                i.peak = i.peak.max(match kind {
                    Kind::Overload => c.payload_ratio,
                    _ => c.mean_roll_kpa.abs().max(c.mean_pitch_kpa.abs()),
                });
                let ev = CycleEvidence {
                    start_ms: c.start_ms,
                    end_ms: c.end_ms,
                    payload_ratio: c.payload_ratio,
                    mean_roll_kpa: c.mean_roll_kpa,
                    mean_pitch_kpa: c.mean_pitch_kpa,
                };
                if i.new.cycles.len() < EVIDENCE_PER_RECORD {
                    i.new.cycles.push(ev);
                } else {
                    i.new.more += 1;
                }
                let raise = level > i.level;
                if raise {
                    self.raise(subject, level);
                }
                if !opened {
                    self.maybe_update(subject, c.known_ms, raise, fleet);
                }
            } else if self.open.contains_key(&subject) {
                let (n, closes) = self.load.clean(self.trucks[t].clean[k]);
                self.trucks[t].clean[k] = n;
                if closes {
                    self.close(subject, c.known_ms, fleet);
                }
            }
        }
        // The cycle's torsion events now have their cause.
        let pending = std::mem::take(&mut self.trucks[t].pending);
        for e in pending {
            if e.start_ms >= c.start_ms && e.start_ms <= c.end_ms {
                self.by_cycle(e, c.overloaded, c.imbalanced, fleet);
            } else if e.start_ms > c.end_ms {
                self.trucks[t].pending.push(e);
            } else {
                self.road_evidence(e, fleet);
            }
        }
    }

    /// A loaded torsion event whose cycle was judged: the load's when the cycle was flagged.
    fn by_cycle(&mut self, e: PendingEvent, overloaded: bool, imbalanced: bool, fleet: &Fleet) {
        let kind = if imbalanced {
            Kind::OffCentreLoad
        } else {
            Kind::Overload
        };
        let subject = Subject {
            kind,
            of: e.truck,
            strut: 255,
        };
        if (overloaded || imbalanced) && self.open.contains_key(&subject) {
            self.member(subject, &e, fleet);
        } else {
            self.road_evidence(e, fleet);
        }
    }

    fn on_event(&mut self, e: PendingEvent, fleet: &Fleet) {
        let t = e.truck as usize;
        // Sensor: an event on the span of a stuck channel or a spike, of a kind a bad reading makes
        // (a dropout or a clock jump makes no reading, and a cycle's payload is the scale's).
        let reading = !matches!(e.kind, EventKind::Overload | EventKind::PayloadImbalance);
        let explained = self.trucks[t]
            .faults
            .iter()
            .rev()
            .find(|f| {
                reading
                    && matches!(
                        f.2.kind,
                        Kind::Sensor(SensorFault::Stuck) | Kind::Sensor(SensorFault::Spike)
                    )
                    && f.0 <= e.end_ms + FAULT_MARGIN_MS
                    && f.1 >= e.start_ms - FAULT_MARGIN_MS
            })
            .map(|f| f.2)
            .filter(|s| self.open.contains_key(s));
        if let Some(subject) = explained {
            return self.member(subject, &e, fleet);
        }
        let truck_subject = Subject {
            kind: Kind::StrutBias,
            of: e.truck,
            strut: 255,
        };
        let torsion = matches!(e.kind, EventKind::Rack | EventKind::Pitch | EventKind::Roll);
        if self.open.contains_key(&truck_subject)
            && (torsion
                || matches!(
                    e.kind,
                    EventKind::PayloadImbalance | EventKind::StrutResidual
                ))
        {
            return self.member(truck_subject, &e, fleet);
        }
        match e.kind {
            EventKind::Overload | EventKind::PayloadImbalance => {
                let kind = if e.kind == EventKind::Overload {
                    Kind::Overload
                } else {
                    Kind::OffCentreLoad
                };
                let subject = Subject {
                    kind,
                    of: e.truck,
                    strut: 255,
                };
                if self.open.contains_key(&subject) {
                    self.member(subject, &e, fleet);
                } else {
                    self.tally.unattributed_alerts += 1;
                }
            }
            EventKind::StrutResidual => self.tally.unattributed_alerts += 1,
            EventKind::RoughRoad => self.road_evidence(e, fleet),
            EventKind::Rack | EventKind::Pitch | EventKind::Roll => {
                if e.load != LoadState::Loaded {
                    return self.road_evidence(e, fleet);
                }
                match self.trucks[t].last_cycle {
                    Some((a, b, over, imb)) if e.start_ms >= a && e.start_ms <= b => {
                        self.by_cycle(e, over, imb, fleet)
                    }
                    _ => {
                        let ts = &mut self.trucks[t];
                        ts.pending.push(e);
                        if ts.pending.len() > MAX_PENDING {
                            let oldest = ts.pending.remove(0);
                            self.road_evidence(oldest, fleet);
                        }
                    }
                }
            }
        }
    }

    /// A road event: evidence for its segment; the segment's incident opens when the road rule holds,
    /// with the window's events as its first evidence.
    fn road_evidence(&mut self, e: PendingEvent, fleet: &Fleet) {
        if e.segment == u32::MAX {
            self.tally.unattributed_alerts += 1;
            return;
        }
        let subject = Subject {
            kind: Kind::RoughSegment,
            of: e.segment,
            strut: 255,
        };
        let track = self.tracks.entry(e.segment).or_default();
        let holds = self
            .road
            .add(track, e.end_ms, e.truck, e.kind as u8, e.start_ms);
        if self.open.contains_key(&subject) {
            return self.member(subject, &e, fleet);
        }
        if !holds {
            // No cause yet: the segment's incident, if its rule comes to hold within the window, takes
            // it back (below).
            self.tally.unattributed_alerts += 1;
            return;
        }
        let members: Vec<(i64, u32, u8, i64)> = track.recent.iter().copied().collect();
        // The window's earlier events were counted without a cause when they came (a closed episode's
        // track is gone with it, so none of them is a member of another incident).
        self.tally.unattributed_alerts = self
            .tally
            .unattributed_alerts
            .saturating_sub(members.len() as u64 - 1);
        let level = if e.critical {
            Level::Critical
        } else {
            Level::Warning
        };
        self.open_or_get(subject, e.known_ms, members[0].0, level);
        let i = self.open.get_mut(&subject).expect("open");
        for &(at, truck, kind, start_ms) in &members {
            *i.alerts.entry(kind).or_default() += 1;
            i.trucks.insert(truck);
            i.start_ms = i.start_ms.min(at);
            i.last_ms = i.last_ms.max(at);
            // The track keeps an event's kind by its number (`EventKind as u8`).
            let kind = EventKind::ALL.get(kind as usize).copied();
            if let (true, Some(kind)) = (i.new.alerts.len() < EVIDENCE_PER_RECORD, kind) {
                i.new.alerts.push(AlertRef {
                    truck,
                    kind,
                    start_ms,
                });
            } else {
                i.new.more += 1;
            }
        }
        i.segments.insert(e.segment);
        i.peak = members.len() as f64;
        self.tally.alerts_by_cause[Cause::Road as usize] += members.len() as u64;
    }

    /// Add an event to an open incident.
    fn member(&mut self, subject: Subject, e: &PendingEvent, fleet: &Fleet) {
        let cause = subject.kind.cause();
        let window = (cause == Cause::Road)
            .then(|| self.tracks.get(&subject.of).map_or(0, |t| t.recent.len()));
        let i = self.open.get_mut(&subject).expect("open");
        i.add_alert(e);
        if let Some(n) = window {
            i.peak = i.peak.max(n as f64);
        }
        self.tally.alerts_by_cause[cause as usize] += 1;
        let raise = e.critical && cause == Cause::Road && i.level < Level::Critical;
        if raise {
            self.raise(subject, Level::Critical);
        }
        self.maybe_update(subject, e.known_ms, raise, fleet);
    }

    /// Open the incident of `subject`, or find it open; true when opened. Its opening record is
    /// written after the input that opened it has added its evidence.
    fn open_or_get(&mut self, subject: Subject, at_ms: i64, start_ms: i64, level: Level) -> bool {
        if self.open.contains_key(&subject) {
            return false;
        }
        let cause = subject.kind.cause();
        self.just_opened.push(subject);
        if let Some(q) = self.quiet_of(cause) {
            self.next_deadline = self.next_deadline.min(start_ms.saturating_add(q));
        }
        self.tally.opened[cause as usize] += 1;
        if level >= Level::Warning {
            self.tally.items += 1;
        }
        self.open.insert(
            subject,
            Incident {
                subject,
                opened_ms: at_ms,
                level,
                start_ms,
                last_ms: start_ms,
                closed_ms: None,
                trucks: BTreeSet::new(),
                segments: BTreeSet::new(),
                alerts: BTreeMap::new(),
                cycles: 0,
                findings: 0,
                peak: 0.0,
                records: 0,
                written_ms: at_ms,
                new: NewEvidence::default(),
                detail: [0.0; 2],
            },
        );
        true
    }

    /// Raise an open incident's level; from info to warning or above it becomes an item.
    fn raise(&mut self, subject: Subject, level: Level) {
        let i = self.open.get_mut(&subject).expect("open");
        if i.level < Level::Warning && level >= Level::Warning {
            self.tally.items += 1;
        }
        i.level = i.level.max(level);
    }

    /// Write the opening records of the incidents the last input opened.
    fn write_opened(&mut self, fleet: &Fleet) {
        for s in std::mem::take(&mut self.just_opened) {
            if let Some(at) = self
                .open
                .get(&s)
                .filter(|i| i.records == 0)
                .map(|i| i.opened_ms)
            {
                self.write(s, record::Change::Opened, at, fleet);
            }
        }
    }

    /// An open incident gained evidence at `at_ms`: written when its last record is `update_interval`
    /// old, or at once when `now` (its level rose).
    fn maybe_update(&mut self, subject: Subject, at_ms: i64, now: bool, fleet: &Fleet) {
        let i = &self.open[&subject];
        if i.records > 0 && (now || at_ms - i.written_ms >= self.update_ms) {
            self.write(subject, record::Change::Updated, at_ms, fleet);
        }
    }

    fn close(&mut self, subject: Subject, at_ms: i64, fleet: &Fleet) {
        let Some(i) = self.open.get(&subject) else {
            return;
        };
        if i.records == 0 {
            // Opened by the same input: its opening record comes first.
            let opened = i.opened_ms;
            self.write(subject, record::Change::Opened, opened, fleet);
        }
        let i = self.open.get_mut(&subject).expect("open");
        i.closed_ms = Some(at_ms);
        self.tally.closed[subject.kind.cause() as usize] += 1;
        self.write(subject, record::Change::Closed, at_ms, fleet);
        self.open.remove(&subject);
        if subject.kind.cause() == Cause::Road {
            // A new episode starts from nothing.
            self.tracks.remove(&subject.of);
        }
    }

    fn write(&mut self, subject: Subject, change: record::Change, at_ms: i64, fleet: &Fleet) {
        let i = self.open.get_mut(&subject).expect("open");
        let rec = record::IncidentRecord::of(i, change, at_ms, &self.site, fleet, &self.names);
        i.records += 1;
        i.written_ms = at_ms;
        i.new = NewEvidence::default();
        self.records.push(rec);
    }

    /// The layer's state, for the daemon's snapshot.
    pub fn save_state(&self, out: &mut Vec<u8>) {
        let open: Vec<&Incident> = self.open.values().collect();
        Snap::save(&open.len(), out);
        for i in open {
            i.save(out);
        }
        Snap::save(&self.tracks, out);
        Snap::save(&self.trucks, out);
        Snap::save(&self.tally, out);
        Snap::save(&self.waiting, out);
        Snap::save(&self.clock_ms, out);
        Snap::save(&self.watermark_ms, out);
    }

    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<(), SnapError> {
        let n: usize = Snap::load(r)?;
        self.open.clear();
        for _ in 0..n {
            let i: Incident = Snap::load(r)?;
            self.open.insert(i.subject, i);
        }
        self.tracks = Snap::load(r)?;
        self.trucks = load_exactly(r, self.trucks.len(), "incident trucks")?;
        self.tally = Snap::load(r)?;
        self.waiting = Snap::load(r)?;
        self.clock_ms = Snap::load(r)?;
        self.watermark_ms = Snap::load(r)?;
        self.next_deadline = i64::MIN;
        Ok(())
    }
}

impl Incident {
    pub fn has_new(&self) -> bool {
        let n = &self.new;
        !(n.alerts.is_empty() && n.cycles.is_empty() && n.spans.is_empty() && n.more == 0)
    }
}
