//! Checks on a sample that no longer depend on where it came from: the per-truck time order and duplicates,
//! and the physical limits. The CSV reader applies the limits field by field as it converts; live ingest,
//! whose samples arrive already in SI form, applies [`SampleLimits::check`] to the whole record. Both use
//! the same limit functions, so a row and a live sample are judged alike.

use super::reject::RejectReason;
use haulmon_core::config::Config;
use haulmon_core::fleet::Fleet;
use haulmon_core::sample::{PositionKind, StrutSample};
use haulmon_core::time::format_utc_ms;

/// The configured physical limits (`[validation]`).
#[derive(Debug, Clone, Copy)]
pub struct SampleLimits {
    pub max_speed_mps: f64,
    pub max_payload_factor: f64,
    pub max_strut_kpa: f64,
    pub max_forward_jump_ms: i64,
    pub max_service_hours: f64,
    pub max_grid_m: f64,
    /// Sample times allowed, ms since the epoch: [start of earliest_year, end of latest_year).
    pub time_ms: (i64, i64),
    pub years: (i16, i16),
}

impl SampleLimits {
    pub fn from_config(config: &Config) -> SampleLimits {
        SampleLimits {
            max_speed_mps: config.validation.max_speed_kmh / 3.6,
            max_payload_factor: config.validation.max_payload_factor,
            max_strut_kpa: config.validation.max_strut_kpa,
            max_forward_jump_ms: (config.validation.max_forward_jump_s * 1000.0) as i64,
            max_service_hours: config.validation.max_service_hours,
            max_grid_m: config.validation.max_grid_coordinate_m,
            time_ms: (
                year_start_ms(config.validation.earliest_year),
                year_start_ms(config.validation.latest_year.saturating_add(1)),
            ),
            years: (
                config.validation.earliest_year,
                config.validation.latest_year,
            ),
        }
    }

    /// A sample time within `validation.earliest_year` to `latest_year`.
    #[inline]
    pub fn time(&self, time_ms: i64) -> Result<(), RejectReason> {
        if (self.time_ms.0..self.time_ms.1).contains(&time_ms) {
            return Ok(());
        }
        Err(self.time_error(time_ms))
    }

    #[cold]
    fn time_error(&self, time_ms: i64) -> RejectReason {
        let year = jiff::Timestamp::from_millisecond(time_ms)
            .map(|t| t.to_zoned(jiff::tz::TimeZone::UTC).year() as f64)
            .unwrap_or(time_ms as f64 / 3.156e10 + 1970.0);
        out_of_range(
            "time",
            year.floor(),
            format!(
                "year, allowed validation.earliest_year {} to latest_year {}",
                self.years.0, self.years.1
            ),
        )
    }

    /// A grid position within ± `validation.max_grid_coordinate_m` (a NaN z, absent, passes): one
    /// branch on the hot path.
    #[inline]
    pub fn grid(&self, x: f64, y: f64, z: f64) -> Result<(), RejectReason> {
        let m = self.max_grid_m;
        if x.abs() <= m && y.abs() <= m && !(z.abs() > m) {
            return Ok(());
        }
        Err(self.grid_error(x, y, z))
    }

    #[cold]
    fn grid_error(&self, x: f64, y: f64, z: f64) -> RejectReason {
        let (name, v) = [("x", x), ("y", y), ("z", z)]
            .into_iter()
            // The first one out of bounds (a NaN z never gets here: grid passes it).
            .find(|(_, v)| !(v.abs() <= self.max_grid_m))
            .unwrap_or(("x", x));
        if !v.is_finite() {
            return not_finite(name, v);
        }
        out_of_range(
            name,
            v,
            format!(
                "m, beyond validation.max_grid_coordinate_m = {}",
                self.max_grid_m
            ),
        )
    }

    // Each check is an inlined comparison that NaN fails; the reason is built out of line (`#[cold]`), so
    // the per-field cost in the CSV reader's hot loop is a compare and a predicted branch.

    #[inline]
    pub fn strut(&self, name: &'static str, kpa: f64) -> Result<(), RejectReason> {
        if (0.0..=self.max_strut_kpa).contains(&kpa) {
            Ok(())
        } else {
            Err(self.strut_error(name, kpa))
        }
    }

    #[cold]
    fn strut_error(&self, name: &'static str, kpa: f64) -> RejectReason {
        if !kpa.is_finite() {
            return not_finite(name, kpa);
        }
        if kpa < 0.0 {
            return out_of_range(name, kpa, "strut pressure cannot be negative".into());
        }
        out_of_range(
            name,
            kpa,
            format!(
                "above validation.max_strut_kpa = {} kPa",
                self.max_strut_kpa
            ),
        )
    }

    #[inline]
    pub fn speed(&self, speed_mps: f64) -> Result<(), RejectReason> {
        if (0.0..=self.max_speed_mps).contains(&speed_mps) {
            Ok(())
        } else {
            Err(self.speed_error(speed_mps))
        }
    }

    #[cold]
    fn speed_error(&self, speed_mps: f64) -> RejectReason {
        if !speed_mps.is_finite() {
            return not_finite("speed", speed_mps);
        }
        out_of_range(
            "speed",
            speed_mps * 3.6,
            format!("km/h, allowed 0 to {:.0}", self.max_speed_mps * 3.6),
        )
    }

    #[inline]
    pub fn payload(&self, payload_t: f64, rated_t: f64) -> Result<(), RejectReason> {
        if (0.0..=self.max_payload_factor * rated_t).contains(&payload_t) {
            Ok(())
        } else {
            Err(self.payload_error(payload_t, rated_t))
        }
    }

    #[cold]
    fn payload_error(&self, payload_t: f64, rated_t: f64) -> RejectReason {
        if !payload_t.is_finite() {
            return not_finite("payload", payload_t);
        }
        out_of_range(
            "payload",
            payload_t,
            format!(
                "tonnes, allowed 0 to {} x rated {} t",
                self.max_payload_factor, rated_t
            ),
        )
    }

    /// Service hours may be absent (NaN), never negative.
    #[inline]
    pub fn service_hours(&self, h: f64) -> Result<(), RejectReason> {
        if h < 0.0 || h.is_infinite() || h > self.max_service_hours {
            return Err(self.service_hours_error(h));
        }
        Ok(())
    }

    #[cold]
    fn service_hours_error(&self, h: f64) -> RejectReason {
        if h < 0.0 {
            return out_of_range("service_hours", h, "cannot be negative".into());
        }
        out_of_range(
            "service_hours",
            h,
            format!(
                "h, above validation.max_service_hours = {}",
                self.max_service_hours
            ),
        )
    }

    pub fn geodetic(&self, lat: f64, lon: f64) -> Result<(), RejectReason> {
        if !(-90.0..=90.0).contains(&lat) || !(-180.0..=180.0).contains(&lon) {
            return Err(out_of_range(
                "lat/lon",
                lat,
                "not a position on Earth".into(),
            ));
        }
        Ok(())
    }

    /// Every check a CSV row gets, on a sample that arrived as a binary record (live ingest).
    pub fn check(&self, s: &StrutSample, fleet: &Fleet) -> Result<(), RejectReason> {
        if s.truck as usize >= fleet.len() {
            return Err(RejectReason::UnknownEquipment(format!(
                "fleet index {} (the fleet has {} trucks)",
                s.truck,
                fleet.len()
            )));
        }
        if s.load_state > 1 {
            return Err(RejectReason::BadPayloadStatus(format!(
                "load_state {}",
                s.load_state
            )));
        }
        self.time(s.time_ms)?;
        for (k, name) in ["lf", "rf", "lr", "rr"].into_iter().enumerate() {
            self.strut(name, s.strut_kpa[k] as f64)?;
        }
        self.speed(s.speed_mps as f64)?;
        self.payload(s.payload_t as f64, fleet.model_of(s.truck).rated_payload_t)?;
        self.service_hours(s.service_hours_h)?;
        match s.position_kind {
            k if k == PositionKind::None as u8 => {}
            k if k == PositionKind::Grid as u8 => {
                self.grid(s.pos_a, s.pos_b, s.pos_c)?;
            }
            k if k == PositionKind::Geodetic as u8 => self.geodetic(s.pos_a, s.pos_b)?,
            k => {
                return Err(out_of_range(
                    "position_kind",
                    k as f64,
                    "allowed 0 (none), 1 (grid), 2 (geodetic)".into(),
                ))
            }
        }
        Ok(())
    }
}

/// 00:00 UTC on 1 January of `year`, ms since the epoch (a year past 9999 is the end of time).
fn year_start_ms(year: i16) -> i64 {
    jiff::civil::Date::new(year, 1, 1)
        .ok()
        .and_then(|d| d.to_zoned(jiff::tz::TimeZone::UTC).ok())
        .map_or(i64::MAX, |z| z.timestamp().as_millisecond())
}

fn out_of_range(column: &'static str, value: f64, limit: String) -> RejectReason {
    RejectReason::OutOfRange {
        column,
        value,
        limit,
    }
}

fn not_finite(column: &'static str, value: f64) -> RejectReason {
    RejectReason::NotANumber {
        column,
        value: value.to_string(),
    }
}

/// Samples in a row, each within the jump limit of the one before, that make a jump real (a clock reset
/// or a long stop): the last of them is accepted and becomes the truck's time; the ones before it are
/// rejected as `time_jump`.
pub const JUMP_CONFIRMATIONS: u32 = 3;

/// The most samples of one truck at one millisecond: a logger writes one or two (two 30 ft samples in
/// a second at speed share a second, not a millisecond). Each new one is compared with all of them, so
/// a repeat is caught at any count (#37: after 64 at one timestamp repeats went through).
pub const MAX_AT_ONE_TIME: usize = 4096;

/// The forward-jump rule for a sample at `time_ms` after one at `last` (`i64::MIN`: none): further ahead
/// than `max_jump_ms` is a `time_jump`, until [`JUMP_CONFIRMATIONS`] such samples in a row agree with
/// each other (`ahead` holds the run). `Ok(true)` when this sample confirms a jump, `Ok(false)` when it
/// is no jump; either way the run is over. Shared by the merge's per-truck order and each file's own
/// judgement ([`crate::file_order`]).
pub fn jump_gate(
    last: i64,
    ahead: &mut Option<(i64, u32)>,
    time_ms: i64,
    max_jump_ms: i64,
) -> Result<bool, RejectReason> {
    // i128: `time_ms` may be anything an export or a sender puts there, i64::MAX included.
    let gap = time_ms as i128 - last as i128;
    if last == i64::MIN || gap <= max_jump_ms as i128 {
        *ahead = None;
        return Ok(false);
    }
    let run = match *ahead {
        Some((prev, n))
            if time_ms >= prev && time_ms as i128 - prev as i128 <= max_jump_ms as i128 =>
        {
            n + 1
        }
        _ => 1,
    };
    if run < JUMP_CONFIRMATIONS {
        *ahead = Some((time_ms, run));
        return Err(RejectReason::TimeJump {
            previous: format_utc_ms(last),
            ahead_s: gap as f64 / 1000.0,
            limit_s: max_jump_ms as f64 / 1000.0,
        });
    }
    *ahead = None;
    Ok(true)
}

/// Per-truck time order, forward jumps and exact-duplicate detection.
pub struct TruckOrder {
    last_ms: Vec<i64>,
    /// Accepted samples at `last_ms`, to recognise an exact repeat (exports sometimes repeat rows, and
    /// several samples may share one timestamp second).
    same_time: Vec<Vec<StrutSample>>,
    max_jump_ms: i64,
    /// Per truck: the latest of a run of samples beyond the jump limit that agree with each other, and
    /// how many there were.
    ahead: Vec<Option<(i64, u32)>>,
}

impl TruckOrder {
    /// For `n` trucks; a sample more than `max_forward_jump_ms` ahead of its truck's last is a jump.
    pub fn new(n: usize, max_forward_jump_ms: i64) -> TruckOrder {
        TruckOrder {
            last_ms: vec![i64::MIN; n],
            same_time: vec![Vec::new(); n],
            max_jump_ms: max_forward_jump_ms,
            ahead: vec![None; n],
        }
    }

    pub fn check(&mut self, s: &StrutSample) -> Result<(), RejectReason> {
        self.check_judged(s, false)
    }

    /// [`TruckOrder::check`] for a sample its own file confirmed as a real jump ([`crate::file_order`]):
    /// three rows of the file in a row agreed on it, so the jump gate passes it; order and repeats are
    /// still judged.
    pub fn check_judged(
        &mut self,
        s: &StrutSample,
        jump_confirmed: bool,
    ) -> Result<(), RejectReason> {
        let t = s.truck as usize;
        let last = self.last_ms[t];
        if s.time_ms < last {
            return Err(RejectReason::TimeBackwards {
                previous: format_utc_ms(last),
                previous_ms: last,
            });
        }
        if !jump_confirmed {
            jump_gate(last, &mut self.ahead[t], s.time_ms, self.max_jump_ms)?;
        }
        // In order (or a confirmed jump): any run of jumps before it was a glitch, or is now the time.
        self.ahead[t] = None;
        if s.time_ms == last {
            if self.same_time[t].iter().any(|prev| bitwise_eq(prev, s)) {
                return Err(RejectReason::Duplicate);
            }
            if self.same_time[t].len() >= MAX_AT_ONE_TIME {
                return Err(RejectReason::Crowded {
                    limit: MAX_AT_ONE_TIME,
                });
            }
        }
        self.take(s);
        Ok(())
    }

    /// An already accepted sample (the daemon's journal, at start) becomes its truck's latest, unchecked:
    /// the journal holds what passed these checks, confirmed jumps included.
    pub fn restore(&mut self, s: &StrutSample) {
        let t = s.truck as usize;
        if s.time_ms >= self.last_ms[t] {
            self.ahead[t] = None;
            self.take(s);
        }
    }

    /// The per-truck state, for the daemon's snapshot (the jump limit comes from the config).
    pub fn save_state(&self, out: &mut Vec<u8>) {
        use haulmon_core::snapshot::Snap;
        self.last_ms.save(out);
        self.same_time.save(out);
        self.ahead.save(out);
    }

    /// Take the state [`TruckOrder::save_state`] wrote, for the same fleet.
    pub fn load_state(
        &mut self,
        r: &mut haulmon_core::snapshot::Reader<'_>,
    ) -> Result<(), haulmon_core::snapshot::SnapError> {
        use haulmon_core::snapshot::load_exactly;
        let n = self.last_ms.len();
        self.last_ms = load_exactly(r, n, "trucks")?;
        self.same_time = load_exactly(r, n, "trucks")?;
        self.ahead = load_exactly(r, n, "trucks")?;
        Ok(())
    }

    /// The state of the trucks `batch` touches, so that its checks can be undone when the batch cannot
    /// be kept (the daemon's journal refused the write): the resent batch is then judged as the first
    /// time.
    pub fn checkpoint(&self, batch: &[StrutSample]) -> OrderCheckpoint {
        let mut saved: Vec<SavedTruck> = Vec::new();
        for s in batch {
            let t = s.truck as usize;
            if t < self.last_ms.len() && !saved.iter().any(|e| e.truck == t) {
                saved.push(SavedTruck {
                    truck: t,
                    last_ms: self.last_ms[t],
                    same_time: self.same_time[t].clone(),
                    ahead: self.ahead[t],
                });
            }
        }
        OrderCheckpoint(saved)
    }

    /// Undo every check since `checkpoint`.
    pub fn roll_back(&mut self, checkpoint: OrderCheckpoint) {
        for e in checkpoint.0 {
            self.last_ms[e.truck] = e.last_ms;
            self.same_time[e.truck] = e.same_time;
            self.ahead[e.truck] = e.ahead;
        }
    }

    fn take(&mut self, s: &StrutSample) {
        let t = s.truck as usize;
        if s.time_ms != self.last_ms[t] {
            self.same_time[t].clear();
            self.last_ms[t] = s.time_ms;
        }
        // Bounded: only samples sharing one millisecond timestamp are kept, at most MAX_AT_ONE_TIME
        // (`check` refuses more; the journal's restore takes what it held).
        if self.same_time[t].len() < MAX_AT_ONE_TIME {
            self.same_time[t].push(*s);
        }
    }
}

/// What [`TruckOrder::checkpoint`] saved.
pub struct OrderCheckpoint(Vec<SavedTruck>);

struct SavedTruck {
    truck: usize,
    last_ms: i64,
    same_time: Vec<StrutSample>,
    ahead: Option<(i64, u32)>,
}

/// Field-by-field equality that treats NaN (absent position) as equal to itself.
fn bitwise_eq(a: &StrutSample, b: &StrutSample) -> bool {
    a.time_ms == b.time_ms
        && a.service_hours_h.to_bits() == b.service_hours_h.to_bits()
        && a.pos_a.to_bits() == b.pos_a.to_bits()
        && a.pos_b.to_bits() == b.pos_b.to_bits()
        && a.pos_c.to_bits() == b.pos_c.to_bits()
        && a.strut_kpa.map(f32::to_bits) == b.strut_kpa.map(f32::to_bits)
        && a.speed_mps.to_bits() == b.speed_mps.to_bits()
        && a.payload_t.to_bits() == b.payload_t.to_bits()
        && a.truck == b.truck
        && a.gear == b.gear
        && a.load_state == b.load_state
        && a.position_kind == b.position_kind
}

#[cfg(test)]
mod tests {
    use super::*;

    /// #16 item 5: values no truck can have are out of range, never a baseline or `inf`. At 8111aae
    /// year 0000, `service_hours = 1e308` and `x_m = 1e308` were accepted.
    #[test]
    fn impossible_times_hours_and_positions_are_out_of_range() {
        let limits = SampleLimits::from_config(&Config::default());
        let year = |y: i16| year_start_ms(y);
        assert!(limits.time(year(2019)).is_ok());
        assert!(limits.time(year(2201) - 1).is_ok(), "the last ms of 2200");
        for t in [
            year(2201),
            year(1979),
            i64::MAX,
            i64::MIN,
            -62_167_219_200_000,
        ] {
            let e = limits.time(t).unwrap_err();
            assert_eq!(e.code(), "out_of_range", "{t}");
        }
        assert!(limits.service_hours(168_805.8).is_ok());
        assert_eq!(
            limits.service_hours(1e308).unwrap_err().code(),
            "out_of_range"
        );
        assert!(limits.grid(2_500.0, -40.0, f64::NAN).is_ok());
        let e = limits.grid(1e308, 0.0, 0.0).unwrap_err();
        assert_eq!(e.to_string().split(" is ").next(), Some("`x` = 1e308"));
        let e = limits.grid(0.0, 0.0, -2e8).unwrap_err();
        assert_eq!(e.to_string().split(" is ").next(), Some("`z` = -200000000"));
        assert_eq!(
            limits.grid(0.0, f64::NAN, 0.0).unwrap_err().code(),
            "not_a_number"
        );
    }

    #[test]
    fn a_rolled_back_batch_is_judged_again_as_the_first_time() {
        let mut order = TruckOrder::new(2, 1_000);
        order.check(&at(0, 100)).unwrap();
        let batch = [at(0, 200), at(1, 50), at(0, 200), at(0, 5_000), at(9, 1)];
        let judge = |order: &mut TruckOrder| -> Vec<bool> {
            batch
                .iter()
                .filter(|s| s.truck < 2)
                .map(|s| order.check(s).is_ok())
                .collect()
        };
        let cp = order.checkpoint(&batch);
        let first = judge(&mut order);
        // The repeat is a duplicate and the far sample a jump.
        assert_eq!(first, [true, true, false, false]);
        order.roll_back(cp);
        assert_eq!(judge(&mut order), first);
        // Without the roll-back the same batch would be all repeats.
        assert_eq!(judge(&mut order), [false, false, false, false]);
    }

    fn at(truck: u32, time_ms: i64) -> StrutSample {
        StrutSample {
            time_ms,
            truck,
            ..StrutSample::default()
        }
    }

    const DAY: i64 = 86_400_000;

    /// An exact repeat is a duplicate at any count of samples at one millisecond (on 0bddbb9 only the
    /// first 64 were compared: the 65th's repeat was accepted), and there are at most MAX_AT_ONE_TIME.
    #[test]
    fn a_repeat_is_a_duplicate_at_any_count_at_one_time() {
        let mut order = TruckOrder::new(1, DAY);
        let nth = |k: usize| StrutSample {
            speed_mps: k as f32,
            ..at(0, 1_000)
        };
        for k in 0..MAX_AT_ONE_TIME {
            assert_eq!(order.check(&nth(k)), Ok(()), "{k}");
        }
        for k in [0, 63, 64, 65, 1000, MAX_AT_ONE_TIME - 1] {
            assert_eq!(order.check(&nth(k)), Err(RejectReason::Duplicate), "{k}");
        }
        assert_eq!(
            order.check(&nth(MAX_AT_ONE_TIME)).unwrap_err().code(),
            "too_many_at_one_time"
        );
        // The next millisecond starts afresh.
        assert_eq!(order.check(&at(0, 1_001)), Ok(()));
    }

    fn codes(order: &mut TruckOrder, times: &[i64]) -> Vec<&'static str> {
        times
            .iter()
            .map(|&t| order.check(&at(0, t)).map_or_else(|r| r.code(), |()| "ok"))
            .collect()
    }

    /// One sample at the end of time must not become the truck's time (8111aae took it, and rejected
    /// every later sample of the truck as `time_backwards`).
    #[test]
    fn one_far_future_sample_does_not_poison_its_truck() {
        let mut order = TruckOrder::new(2, 7 * DAY);
        assert_eq!(
            codes(
                &mut order,
                &[
                    1_000,
                    2_000,
                    i64::MAX,
                    3_000,
                    4_000,
                    i64::MAX,
                    i64::MAX,
                    5_000
                ]
            ),
            [
                "ok",
                "ok",
                "time_jump",
                "ok",
                "ok",
                "time_jump",
                "time_jump",
                "ok"
            ]
        );
        // Another truck is not affected; a first sample has nothing to jump from.
        assert!(order.check(&at(1, i64::MAX - 1)).is_ok());
    }

    /// A real jump (the clock reset forward, or a long stop) is taken once three samples in a row agree;
    /// the two before are rejected and kept.
    #[test]
    fn a_jump_that_three_samples_agree_on_is_taken() {
        let mut order = TruckOrder::new(1, 7 * DAY);
        let far = 30 * DAY;
        assert_eq!(
            codes(
                &mut order,
                &[0, 1_000, far, far + 1_000, far + 2_000, far + 3_000, 2_000]
            ),
            [
                "ok",
                "ok",
                "time_jump",
                "time_jump",
                "ok",
                "ok",
                "time_backwards"
            ]
        );
        // Within the limit is no jump at all.
        let mut order = TruckOrder::new(1, 7 * DAY);
        assert_eq!(
            codes(&mut order, &[0, 6 * DAY, 13 * DAY]),
            ["ok", "ok", "ok"]
        );
    }

    #[test]
    fn restored_samples_set_the_time_unchecked() {
        let mut order = TruckOrder::new(1, 7 * DAY);
        order.restore(&at(0, 0));
        order.restore(&at(0, 30 * DAY)); // a jump confirmed before the restart
        assert_eq!(
            codes(&mut order, &[30 * DAY + 1, 1]),
            ["ok", "time_backwards"]
        );
    }
}
