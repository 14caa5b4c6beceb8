//! [`Config::validate`]: every value checked against what the program can take — finite, within a
//! documented physical range, within what memory and time allow — so that a config that `config check`
//! passes never makes replay or the daemon panic or abort (#37). Each limit is stated in docs/CONFIG.md.

use super::*;

impl Config {
    /// Check values that types alone cannot: positive limits, consistent hysteresis, known models.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid {
            origin: origin.to_string(),
            key: key.to_string(),
            message: crate::text::short_numbers(&message),
        };
        if self.site_id.trim().is_empty() {
            return Err(bad("site_id", "must not be empty".into()));
        }
        // Site and equipment ids are part of every alert and incident id, and of the feed's paths.
        if let Some(problem) = crate::text::name_problem(&self.site_id) {
            return Err(bad("site_id", problem));
        }
        for id in self.fleet.keys() {
            if let Some(problem) = crate::text::name_problem(id) {
                return Err(bad(&format!("fleet.{}", id.escape_debug()), problem));
            }
        }
        if jiff::tz::TimeZone::get(&self.time_zone).is_err() {
            return Err(bad(
                "time_zone",
                format!("`{}` is not a known IANA time zone", self.time_zone),
            ));
        }
        let t = &self.thresholds;
        let positive = [
            ("thresholds.torsion_kpa", t.torsion_kpa),
            ("thresholds.torsion_release_kpa", t.torsion_release_kpa),
            (
                "thresholds.rough_road_dynamic_kpa",
                t.rough_road_dynamic_kpa,
            ),
            (
                "thresholds.rough_road_release_kpa",
                t.rough_road_release_kpa,
            ),
            (
                "thresholds.smooth_road_dynamic_kpa",
                t.smooth_road_dynamic_kpa,
            ),
            (
                "thresholds.baseline_time_constant_s",
                t.baseline_time_constant_s,
            ),
            ("thresholds.max_sample_gap_s", t.max_sample_gap_s),
            (
                "payload_policy.over_factor",
                self.payload_policy.over_factor,
            ),
            (
                "payload_policy.never_factor",
                self.payload_policy.never_factor,
            ),
            (
                "payload_policy.imbalance_roll_kpa",
                self.payload_policy.imbalance_roll_kpa,
            ),
            (
                "payload_policy.imbalance_pitch_kpa",
                self.payload_policy.imbalance_pitch_kpa,
            ),
            (
                "payload_policy.max_cycle_gap_s",
                self.payload_policy.max_cycle_gap_s,
            ),
            ("validation.max_speed_kmh", self.validation.max_speed_kmh),
            (
                "validation.max_payload_factor",
                self.validation.max_payload_factor,
            ),
            ("validation.max_strut_kpa", self.validation.max_strut_kpa),
            (
                "validation.max_forward_jump_s",
                self.validation.max_forward_jump_s,
            ),
            (
                "validation.max_service_hours",
                self.validation.max_service_hours,
            ),
            (
                "validation.max_grid_coordinate_m",
                self.validation.max_grid_coordinate_m,
            ),
        ];
        self.incidents.validate(&bad)?;
        self.frame_fatigue.validate(&bad)?;
        let v = &self.validation;
        if !(1970..=9999).contains(&v.earliest_year)
            || !(1970..=9999).contains(&v.latest_year)
            || v.earliest_year > v.latest_year
        {
            // The key named is the one out of range (earliest_year when both are, or they cross).
            let key = if (1970..=9999).contains(&v.earliest_year)
                && !(1970..=9999).contains(&v.latest_year)
            {
                "validation.latest_year"
            } else {
                "validation.earliest_year"
            };
            return Err(bad(
                key,
                format!(
                    "earliest_year {} and latest_year {} must be 1970 to 9999, earliest first",
                    v.earliest_year, v.latest_year
                ),
            ));
        }
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key, format!("must be a positive number, got {v}")));
            }
        }
        // Limits below these reject every row of a real log (found from outside on #37: 1e-300 for
        // any of them passed and then rejected all 5,264 rows of a sample file): the least a site could
        // mean — a crawl, the rated payload, a strut's lowest working pressure, a minute, a new truck's
        // meter, a small pit.
        let v_limits = &self.validation;
        for (key, v, least) in [
            ("validation.max_speed_kmh", v_limits.max_speed_kmh, 1.0),
            (
                "validation.max_payload_factor",
                v_limits.max_payload_factor,
                1.0,
            ),
            ("validation.max_strut_kpa", v_limits.max_strut_kpa, 1000.0),
            (
                "validation.max_forward_jump_s",
                v_limits.max_forward_jump_s,
                60.0,
            ),
            (
                "validation.max_service_hours",
                v_limits.max_service_hours,
                100.0,
            ),
            (
                "validation.max_grid_coordinate_m",
                v_limits.max_grid_coordinate_m,
                1000.0,
            ),
        ] {
            if v < least {
                return Err(bad(key, format!("must be at least {least}, got {v}")));
            }
        }
        if !(t.min_event_duration_s.is_finite() && t.min_event_duration_s >= 0.0) {
            return Err(bad(
                "thresholds.min_event_duration_s",
                "must be zero or more".into(),
            ));
        }
        if t.torsion_release_kpa > t.torsion_kpa {
            return Err(bad(
                "thresholds.torsion_release_kpa",
                format!(
                    "must not exceed thresholds.torsion_kpa ({}), got {}",
                    t.torsion_kpa, t.torsion_release_kpa
                ),
            ));
        }
        if t.rough_road_release_kpa > t.rough_road_dynamic_kpa {
            return Err(bad(
                "thresholds.rough_road_release_kpa",
                format!(
                    "must not exceed thresholds.rough_road_dynamic_kpa ({}), got {}",
                    t.rough_road_dynamic_kpa, t.rough_road_release_kpa
                ),
            ));
        }
        if !(t.critical_factor.is_finite() && t.critical_factor >= 1.0) {
            return Err(bad(
                "thresholds.critical_factor",
                "must be at least 1".into(),
            ));
        }
        let p = &self.payload_policy;
        if p.never_factor < p.over_factor {
            return Err(bad(
                "payload_policy.never_factor",
                "must be at least payload_policy.over_factor".into(),
            ));
        }
        if !(0.0..=1.0).contains(&p.over_share_limit) {
            return Err(bad(
                "payload_policy.over_share_limit",
                "must be a share between 0 and 1".into(),
            ));
        }
        let l = &self.live;
        if l.out_dir.trim().is_empty() {
            return Err(bad("live.out_dir", "must not be empty".into()));
        }
        if l.service_prefix.is_empty() || l.service_prefix.len() > 128 {
            return Err(bad(
                "live.service_prefix",
                "must be 1 to 128 characters".into(),
            ));
        }
        for (key, v) in [
            (
                "live.subscriber_buffer_batches",
                l.subscriber_buffer_batches,
            ),
            ("live.max_batch_samples", l.max_batch_samples),
            ("live.max_publishers", l.max_publishers),
        ] {
            if v == 0 {
                return Err(bad(key, "must be at least 1".into()));
            }
        }
        // 2^28 samples are 19 GiB of memory: more is a typo, not a plan.
        if l.publisher_spool_samples > 1 << 28 {
            return Err(bad(
                "live.publisher_spool_samples",
                "must be at most 268435456".into(),
            ));
        }
        // The journal's reader believes no block larger than this (live::journal::MAX_BLOCK_SAMPLES).
        if l.max_batch_samples > 1 << 20 {
            return Err(bad(
                "live.max_batch_samples",
                "must be at most 1048576".into(),
            ));
        }
        if l.recording_chunk_kib == 0 {
            return Err(bad("live.recording_chunk_kib", "must be at least 1".into()));
        }
        // Minutes, fractions allowed (a test or a small site may want seconds); a week at most.
        if !(l.report_interval_minutes.is_finite()
            && (0.0..=10_080.0).contains(&l.report_interval_minutes))
        {
            return Err(bad(
                "live.report_interval_minutes",
                "must be 0 (at shutdown only) to 10080 minutes".into(),
            ));
        }
        if !(l.snapshot_interval_minutes.is_finite()
            && (0.0..=10_080.0).contains(&l.snapshot_interval_minutes))
        {
            return Err(bad(
                "live.snapshot_interval_minutes",
                "must be 0 (never by time) to 10080 minutes".into(),
            ));
        }
        if !(l.recording_keep_days.is_finite() && (0.0..=3_650.0).contains(&l.recording_keep_days))
        {
            return Err(bad(
                "live.recording_keep_days",
                "must be 0 (keep all) to 3650 days".into(),
            ));
        }
        if !(l.journal_keep_days.is_finite() && (0.0..=3_650.0).contains(&l.journal_keep_days)) {
            return Err(bad(
                "live.journal_keep_days",
                "must be 0 to 3650 days".into(),
            ));
        }
        if !(l.log_rotate_mb.is_finite() && (0.001..=1_048_576.0).contains(&l.log_rotate_mb)) {
            return Err(bad(
                "live.log_rotate_mb",
                "must be 0.001 to 1048576 MB".into(),
            ));
        }
        if !(l.log_keep_days.is_finite() && (0.0..=3_650.0).contains(&l.log_keep_days)) {
            return Err(bad(
                "live.log_keep_days",
                "must be 0 (keep all) to 3650 days".into(),
            ));
        }
        if !(l.max_publishers..=1_000_000).contains(&l.max_known_publishers) {
            return Err(bad(
                "live.max_known_publishers",
                "must be live.max_publishers (the publishers connected at once) to 1000000".into(),
            ));
        }
        if !(l.publisher_forget_hours.is_finite()
            && (0.0..=87_600.0).contains(&l.publisher_forget_hours))
        {
            return Err(bad(
                "live.publisher_forget_hours",
                "must be 0 to 87600 hours".into(),
            ));
        }
        if l.housekeeping_interval_ms == 0 {
            return Err(bad(
                "live.housekeeping_interval_ms",
                "must be at least 1".into(),
            ));
        }
        if !l.metrics_addr.is_empty() {
            let Ok(addr) = l.metrics_addr.parse::<std::net::SocketAddr>() else {
                return Err(bad(
                    "live.metrics_addr",
                    format!("`{}` is not an address like 127.0.0.1:9187", l.metrics_addr),
                ));
            };
            if !addr.ip().is_loopback() && !l.metrics_allow_remote {
                return Err(bad(
                    "live.metrics_addr",
                    format!(
                        "`{addr}` is not a loopback address: anyone on the network could read the \
                         metrics; set live.metrics_allow_remote = true to serve them there"
                    ),
                ));
            }
        }
        let f = &self.feed;
        if !f.bind.is_empty() {
            let Ok(addr) = f.bind.parse::<std::net::SocketAddr>() else {
                return Err(bad(
                    "feed.bind",
                    format!("`{}` is not an address like 127.0.0.1:8642", f.bind),
                ));
            };
            if !addr.ip().is_loopback() && f.token.trim().is_empty() {
                return Err(bad(
                    "feed.bind",
                    format!(
                        "`{addr}` is not a loopback address: set feed.token (or HAULMON_FEED_TOKEN) so \
                         that only holders of it can read and change work orders"
                    ),
                ));
            }
        }
        for (key, v, least) in [
            ("feed.max_connections", f.max_connections, 1),
            ("feed.max_event_streams", f.max_event_streams, 1),
            ("feed.max_header_bytes", f.max_header_bytes, 1024),
            ("feed.max_headers", f.max_headers, 8),
            ("feed.max_url_bytes", f.max_url_bytes, 256),
            ("feed.max_body_bytes", f.max_body_bytes, 256),
            ("feed.event_history", f.event_history, 1),
            ("feed.max_pipelined", f.max_pipelined, 1),
        ] {
            if v < least {
                return Err(bad(key, format!("must be at least {least}")));
            }
        }
        if f.max_url_bytes >= f.max_header_bytes {
            return Err(bad(
                "feed.max_url_bytes",
                "must be less than feed.max_header_bytes (the request line is part of the head)"
                    .into(),
            ));
        }
        for (key, v) in [
            ("feed.header_timeout_s", f.header_timeout_s),
            ("feed.body_timeout_s", f.body_timeout_s),
            ("feed.write_timeout_s", f.write_timeout_s),
        ] {
            if !(v.is_finite() && (0.1..=3600.0).contains(&v)) {
                return Err(bad(key, "must be 0.1 to 3600 seconds".into()));
            }
        }
        if !(l.publish_block_timeout_s.is_finite() && l.publish_block_timeout_s >= 0.0) {
            return Err(bad(
                "live.publish_block_timeout_s",
                "must be 0 or more".into(),
            ));
        }
        // zstd reads 0 as its default level (3); a config says which it means.
        if !(-50..=22).contains(&self.recording.zstd_level) || self.recording.zstd_level == 0 {
            return Err(bad(
                "recording.zstd_level",
                "must be -50 to -1 (zstd's fast levels) or 1 to 22".into(),
            ));
        }
        let log = &self.log;
        if log.delimiter.len() != 1 {
            return Err(bad(
                "log.delimiter",
                "must be exactly one ASCII character".into(),
            ));
        }
        if matches!(log.delimiter.as_str(), "\"" | "\n" | "\r") {
            return Err(bad(
                "log.delimiter",
                "cannot be a quote or a line break, which CSV gives their own meaning".into(),
            ));
        }
        let named = log.columns.keyed();
        for (i, (key, name)) in named.iter().enumerate() {
            if let Some((other, _)) = named[..i]
                .iter()
                .find(|(_, n)| !name.is_empty() && n.eq_ignore_ascii_case(name))
            {
                return Err(bad(
                    &format!("log.columns.{key}"),
                    format!("`{name}` is already the column of log.columns.{other}"),
                ));
            }
        }
        if log.max_rejected_rows > 1 << 40 {
            return Err(bad(
                "log.max_rejected_rows",
                "must be 0 to 1099511627776".into(),
            ));
        }
        // A row is held whole with its fields, at up to 20x its length (a row of nothing but
        // delimiters) in each open file: 2^30 aborted on one 700 MB line within 2 GB, and 64 MiB on two
        // files of a 64 MiB line each (#37's outside attacks). At 1 MiB a file holds at most some 20 MB.
        if !(256..=1 << 20).contains(&log.max_record_bytes) {
            return Err(bad(
                "log.max_record_bytes",
                "must be 256 to 1048576 (1 MiB)".into(),
            ));
        }
        if log.loaded_values.is_empty() || log.empty_values.is_empty() {
            return Err(bad(
                "log.loaded_values",
                "loaded_values and empty_values must each list at least one value".into(),
            ));
        }
        for v in &log.loaded_values {
            if log.empty_values.iter().any(|e| e.eq_ignore_ascii_case(v)) {
                return Err(bad(
                    "log.loaded_values",
                    format!("`{v}` is listed as both loaded and empty"),
                ));
            }
        }
        let c = &log.columns;
        for (key, name) in [
            ("log.columns.timestamp", &c.timestamp),
            ("log.columns.equipment", &c.equipment),
            ("log.columns.payload_status", &c.payload_status),
            ("log.columns.speed", &c.speed),
            ("log.columns.payload", &c.payload),
            ("log.columns.lf", &c.lf),
            ("log.columns.rf", &c.rf),
            ("log.columns.lr", &c.lr),
            ("log.columns.rr", &c.rr),
        ] {
            if name.trim().is_empty() {
                return Err(bad(key, "this column is required and must be named".into()));
            }
        }
        let grid = [&c.x, &c.y].iter().filter(|n| !n.is_empty()).count();
        let geo = [&c.lat, &c.lon].iter().filter(|n| !n.is_empty()).count();
        if grid == 1 || geo == 1 {
            return Err(bad(
                "log.columns",
                "position needs both x and y (or both lat and lon), or neither".into(),
            ));
        }
        if grid == 2 && geo == 2 {
            return Err(bad(
                "log.columns",
                "name either mine-grid (x, y) or geodetic (lat, lon) position columns, not both"
                    .into(),
            ));
        }
        if self.truck_models.is_empty() {
            return Err(bad(
                "truck_models",
                "at least one truck model is needed".into(),
            ));
        }
        for (name, m) in &self.truck_models {
            let key = |field: &str| format!("truck_models.{name}.{field}");
            // Ranges around the haul trucks there are (a 793 is mid-range): the structural and
            // pavement models take them, and 1e300 or 5e-324 overflowed them (#37).
            for (field, v, lo, hi) in [
                ("gmw_t", m.gmw_t, 1.0, 1e4),
                ("rated_payload_t", m.rated_payload_t, 0.5, 1e4),
                (
                    "max_static_tire_load_kn",
                    m.max_static_tire_load_kn,
                    1.0,
                    1e5,
                ),
                ("front_strut_area_m2", m.front_strut_area_m2, 1e-4, 10.0),
                ("rear_strut_area_m2", m.rear_strut_area_m2, 1e-4, 10.0),
            ] {
                if !(lo..=hi).contains(&v) {
                    return Err(bad(
                        &key(field),
                        format!("must be {lo:e} to {hi:e}, got {v}"),
                    ));
                }
            }
            // A mine truck's front axle carries a third to a half of it; 5e-324 passed "between 0
            // and 1" and gave a front DFC of -1.8e308 (found from outside on #37).
            if !(0.05..=0.95).contains(&m.front_share) {
                return Err(bad(
                    &key("front_share"),
                    format!("must be 0.05 to 0.95, got {}", m.front_share),
                ));
            }
            if m.rated_payload_t >= m.gmw_t {
                return Err(bad(
                    &key("rated_payload_t"),
                    "must be less than the gross machine weight gmw_t".into(),
                ));
            }
        }
        let margin = self.segments.switch_margin_m;
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(bad(
                "segments.switch_margin_m",
                format!("must be zero or a positive number, got {margin}"),
            ));
        }
        if !(0.0..=1.0).contains(&self.segments.max_unmatched_share) {
            return Err(bad(
                "segments.max_unmatched_share",
                "must be a share from 0 to 1".into(),
            ));
        }
        // The estimate's window is cut into buckets: a window of 1e-300 h made billions of them (#37).
        let (lo, hi) = (0.1, 8784.0);
        if !(lo..=hi).contains(&self.segments.window_h) {
            return Err(bad(
                "segments.window_h",
                format!(
                    "must be {lo} to {hi} h (a leap year), got {}",
                    self.segments.window_h
                ),
            ));
        }
        // Dual tires side by side: their centres some 1 to 2 widths apart (1e300 overflowed the
        // pavement model's contact geometry).
        if !(1.0..=10.0).contains(&self.segments.dual_spacing_tire_widths) {
            return Err(bad(
                "segments.dual_spacing_tire_widths",
                format!(
                    "must be 1 to 10 tire widths, got {}",
                    self.segments.dual_spacing_tire_widths
                ),
            ));
        }
        // A sample this far from every road is off the roads: metres, not the size of the Earth
        // (1e308 overflowed the segment grid's size and indexed past it: #37's outside attack).
        for (key, v) in [
            ("segments.max_distance_m", self.segments.max_distance_m),
            ("segments.switch_margin_m", self.segments.switch_margin_m),
        ] {
            if v > 1e4 {
                return Err(bad(key, format!("must be at most 10000 m, got {v}")));
            }
        }
        for (key, v) in [
            ("segments.max_distance_m", self.segments.max_distance_m),
            ("segments.grading_g_n0_m3", self.segments.grading_g_n0_m3),
            (
                "segments.work_order_priority",
                self.segments.work_order_priority,
            ),
            (
                "segments.transfer_k_microstrain",
                self.segments.transfer_k_microstrain,
            ),
            (
                "segments.transfer_exponent",
                self.segments.transfer_exponent,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key, format!("must be a positive number, got {v}")));
            }
        }
        if let Some(id) = self
            .segments
            .truck_routes
            .keys()
            .find(|id| !self.fleet.contains_key(*id))
        {
            return Err(bad(
                &format!("segments.truck_routes.{id}"),
                "is not an equipment id of [fleet]".into(),
            ));
        }
        // Each load is a Mohr-Coulomb FE solve on the fine mesh per section when not in the shipped table
        // or the cache (about 2.3 s each on two cores): a list of 30 ran the sample's replay past a
        // minute (#37's outside attack).
        let loads = self.segments.fe_surrogate_loads_kn.len();
        if loads > 16 {
            return Err(bad(
                "segments.fe_surrogate_loads_kn",
                format!("must list at most 16 loads ([] = off), got {loads}"),
            ));
        }
        if let Some(v) = self
            .segments
            .fe_surrogate_loads_kn
            .iter()
            .find(|v| !(**v > 0.0 && **v <= 1e5))
        {
            return Err(bad(
                "segments.fe_surrogate_loads_kn",
                format!("every load must be more than 0 and at most 1e5 kN, got {v}"),
            ));
        }
        let sg = &self.segments;
        if !(2..=10_000).contains(&sg.work_order_min_passes) {
            return Err(bad(
                "segments.work_order_min_passes",
                format!("must be 2 to 10000, got {}", sg.work_order_min_passes),
            ));
        }
        if !(sg.work_order_min_passes..=10_000).contains(&sg.work_order_window_passes) {
            return Err(bad(
                "segments.work_order_window_passes",
                format!(
                    "must be from segments.work_order_min_passes ({}) to 10000, got {}",
                    sg.work_order_min_passes, sg.work_order_window_passes
                ),
            ));
        }
        if !(0.5..1.0).contains(&sg.work_order_confidence) {
            return Err(bad(
                "segments.work_order_confidence",
                format!(
                    "must be a one-sided confidence level from 0.5 (the estimate itself) to below 1, got {}",
                    sg.work_order_confidence
                ),
            ));
        }
        // A grading worked when G(n0) fell to this share of its value at opening: a share, and a pass
        // count a segment can reach (NaN, -1 and inf were taken, and no grading was ever judged).
        if !(sg.verify_fraction > 0.0 && sg.verify_fraction <= 1.0) {
            return Err(bad(
                "segments.verify_fraction",
                format!(
                    "must be a share above 0 and at most 1, got {}",
                    sg.verify_fraction
                ),
            ));
        }
        if !(1..=10_000).contains(&sg.verify_passes) {
            return Err(bad(
                "segments.verify_passes",
                format!("must be 1 to 10000, got {}", sg.verify_passes),
            ));
        }
        if !(sg.work_order_rearm_fraction > 0.0 && sg.work_order_rearm_fraction <= 1.0) {
            return Err(bad(
                "segments.work_order_rearm_fraction",
                format!(
                    "must be a share above 0 and at most 1, got {}",
                    sg.work_order_rearm_fraction
                ),
            ));
        }
        if !(1..=1_000_000_000).contains(&sg.work_order_silent_samples) {
            return Err(bad(
                "segments.work_order_silent_samples",
                format!(
                    "must be 1 to 1000000000, got {}",
                    sg.work_order_silent_samples
                ),
            ));
        }
        let r = &self.roads;
        for (key, v) in [
            ("roads.cell_m", r.cell_m),
            ("roads.max_step_m", r.max_step_m),
            ("roads.max_gap_s", r.max_gap_s),
            ("roads.min_traversals", r.min_traversals),
            ("roads.half_width_m", r.half_width_m),
            ("roads.match_m", r.match_m),
            ("roads.min_new_road_m", r.min_new_road_m),
            ("roads.area_join_m", r.area_join_m),
            ("roads.first_learn_hours", r.first_learn_hours),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key, format!("must be a positive number, got {v}")));
            }
        }
        for (key, v) in [
            ("roads.min_speed_kmh", r.min_speed_kmh),
            ("roads.blur_m", r.blur_m),
            ("roads.spur_m", r.spur_m),
            ("roads.move_m", r.move_m),
            ("roads.ramp_grade", r.ramp_grade),
            ("roads.relearn_days", r.relearn_days),
            ("roads.min_window_hours", r.min_window_hours),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(
                    key,
                    format!("must be zero or a positive number, got {v}"),
                ));
            }
        }
        if !(r.keep_share > 0.0 && r.keep_share <= 1.0) {
            return Err(bad(
                "roads.keep_share",
                "must be a share above 0, at most 1".into(),
            ));
        }
        if r.min_area_events == 0 {
            return Err(bad("roads.min_area_events", "must be at least 1".into()));
        }
        if r.cell_m < 0.5 {
            return Err(bad(
                "roads.cell_m",
                "must be at least 0.5 m (finer than a GNSS fix is noise)".into(),
            ));
        }
        // What a mine's roads can be: lengths and distances of roads, not of continents (found from
        // outside on #37: blur_m = 1e20 overflowed the kernel's size, half_width_m = 1.8e308 learned a
        // site with radius inf that the program then refused to read).
        for (key, v, most) in [
            ("roads.cell_m", r.cell_m, 1e3),
            ("roads.blur_m", r.blur_m, 1e3),
            ("roads.half_width_m", r.half_width_m, 1e3),
            ("roads.match_m", r.match_m, 1e4),
            ("roads.move_m", r.move_m, 1e4),
            ("roads.area_join_m", r.area_join_m, 1e4),
            ("roads.max_step_m", r.max_step_m, 1e5),
            ("roads.spur_m", r.spur_m, 1e5),
            ("roads.min_new_road_m", r.min_new_road_m, 1e6),
            ("roads.min_speed_kmh", r.min_speed_kmh, 100.0),
            ("roads.ramp_grade", r.ramp_grade, 1.0),
            ("roads.max_gap_s", r.max_gap_s, 86_400.0),
            ("roads.min_traversals", r.min_traversals, 1e6),
            ("roads.first_learn_hours", r.first_learn_hours, 8784.0),
            ("roads.relearn_days", r.relearn_days, 366.0),
            ("roads.min_window_hours", r.min_window_hours, 8784.0),
            ("roads.min_window_samples", r.min_window_samples as f64, 1e9),
        ] {
            if v > most {
                return Err(bad(key, format!("must be at most {most}, got {v}")));
            }
        }
        // A window of learning is at least an hour (1e-9 days divided by zero, found from outside),
        // and the smoothing at most 50 m: a road is some tens of metres wide, and 1,000 m on 1.35 m
        // cells took replay 59 s.
        if r.relearn_days != 0.0 && r.relearn_days < 1.0 / 24.0 {
            return Err(bad(
                "roads.relearn_days",
                format!(
                    "must be 0 (learn once) or at least an hour (0.0417), got {}",
                    r.relearn_days
                ),
            ));
        }
        if r.blur_m > 50.0 {
            return Err(bad(
                "roads.blur_m",
                format!("must be at most 50 m, got {}", r.blur_m),
            ));
        }
        if r.min_traversals < 0.5 {
            return Err(bad(
                "roads.min_traversals",
                format!(
                    "must be at least 0.5 (below it every cell a trace touched is road), got {}",
                    r.min_traversals
                ),
            ));
        }
        let m = &self.mlr;
        for (key, v) in [
            ("mlr.smoothing_s", m.smoothing_s),
            ("mlr.alert_k", m.alert_k),
            ("mlr.release_k", m.release_k),
            ("mlr.max_gap_s", m.max_gap_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(key, format!("must be a positive number, got {v}")));
            }
        }
        if !(m.min_alert_duration_s.is_finite() && m.min_alert_duration_s >= 0.0) {
            return Err(bad(
                "mlr.min_alert_duration_s",
                "must be zero or more".into(),
            ));
        }
        if m.release_k > m.alert_k {
            return Err(bad("mlr.release_k", "must not exceed mlr.alert_k".into()));
        }
        if let Some(g) = m.gears.iter().find(|g| !(-10..=10).contains(*g)) {
            return Err(bad(
                "mlr.gears",
                format!("gear {g} is no haul truck's: gears are -10 to 10 (negative = reverse)"),
            ));
        }
        let mut seen = std::collections::BTreeSet::new();
        for (i, p) in m.predictors.iter().enumerate() {
            let key = format!("mlr.predictors[{i}]");
            p.check().map_err(|e| bad(&key, e.to_string()))?;
            if !self.truck_models.contains_key(&p.truck_model) {
                return Err(bad(
                    &key,
                    format!(
                        "truck model `{}` has no [truck_models] entry, so no truck would use it",
                        p.truck_model
                    ),
                ));
            }
            if !seen.insert((p.truck_model.clone(), p.load_state.clone())) {
                return Err(bad(
                    &key,
                    format!("a second predictor for {} {}", p.truck_model, p.load_state),
                ));
            }
        }
        for (name, d) in &self.dynamics {
            if !self.truck_models.contains_key(name) {
                return Err(bad(
                    &format!("dynamics.{name}"),
                    "no [truck_models] entry of that name".into(),
                ));
            }
            // Physical ranges a factor of 100 or more around the mine trucks there are (a 793's masses,
            // stiffnesses and geometry are mid-range): the multibody model is built and integrated with
            // them, and values far outside (1e300, 5e-324) overflowed its arrays or its solver (#37).
            for (field, v, lo, hi) in [
                ("body_kg", d.body_kg, 100.0, 1e7),
                ("chassis_kg", d.chassis_kg, 100.0, 1e7),
                ("tire_kg", d.tire_kg, 10.0, 1e5),
                // (0 kg passed, against "a factor of 100 around": found from outside on #37.)
                ("front_axle_kg", d.front_axle_kg, 10.0, 1e6),
                ("rear_axle_kg", d.rear_axle_kg, 10.0, 1e6),
                ("wheelbase_m", d.wheelbase_m, 1.0, 30.0),
                ("front_track_m", d.front_track_m, 0.5, 20.0),
                ("rear_track_m", d.rear_track_m, 0.5, 20.0),
                (
                    "chassis_pitch_inertia_kgm2",
                    d.chassis_pitch_inertia_kgm2,
                    100.0,
                    1e10,
                ),
                (
                    "chassis_roll_inertia_kgm2",
                    d.chassis_roll_inertia_kgm2,
                    100.0,
                    1e10,
                ),
                ("body_mount_k_n_per_m", d.body_mount_k_n_per_m, 1e3, 1e10),
                ("front_strut_k_n_per_m", d.front_strut_k_n_per_m, 1e3, 1e10),
                ("rear_strut_k_n_per_m", d.rear_strut_k_n_per_m, 1e3, 1e10),
                ("tire_k_n_per_m", d.tire_k_n_per_m, 1e3, 1e10),
                ("body_mount_c_ns_per_m", d.body_mount_c_ns_per_m, 0.0, 1e9),
                ("front_strut_c_ns_per_m", d.front_strut_c_ns_per_m, 0.0, 1e9),
                ("rear_strut_c_ns_per_m", d.rear_strut_c_ns_per_m, 0.0, 1e9),
                ("tire_c_ns_per_m", d.tire_c_ns_per_m, 0.0, 1e9),
                ("tire_inflation_kpa", d.tire_inflation_kpa, 50.0, 5000.0),
                ("tire_width_m", d.tire_width_m, 0.05, 5.0),
                (
                    "front_strut_load_ratio",
                    d.front_strut_load_ratio,
                    0.01,
                    100.0,
                ),
                (
                    "rear_strut_load_ratio",
                    d.rear_strut_load_ratio,
                    0.01,
                    100.0,
                ),
            ] {
                if !(lo..=hi).contains(&v) {
                    return Err(bad(
                        &format!("dynamics.{name}.{field}"),
                        format!("must be {lo:e} to {hi:e}, got {v}"),
                    ));
                }
            }
            if !(1..=16).contains(&d.rear_elements_per_side) {
                return Err(bad(
                    &format!("dynamics.{name}.rear_elements_per_side"),
                    format!("must be 1 to 16, got {}", d.rear_elements_per_side),
                ));
            }
        }
        for (name, r) in &self.road_sections {
            // The models mesh and integrate every layer: 80 layers took 10 GB and 4 minutes (#37). A
            // haul road has four (seed Table 2.1: wearing course, base, subbase, subgrade).
            if !(1..=MAX_ROAD_LAYERS).contains(&r.layers.len()) {
                return Err(bad(
                    &format!("road_sections.{name}.layers"),
                    format!(
                        "needs 1 to {MAX_ROAD_LAYERS} layers, got {}",
                        r.layers.len()
                    ),
                ));
            }
            let depth: f64 = r.layers.iter().map(|l| l.thickness_m).sum();
            if !(depth <= MAX_ROAD_DEPTH_M) {
                return Err(bad(
                    &format!("road_sections.{name}.layers"),
                    format!("are {depth} m deep together; at most {MAX_ROAD_DEPTH_M} m"),
                ));
            }
            for (i, l) in r.layers.iter().enumerate() {
                let key = format!("road_sections.{name}.layers[{i}]");
                if !((0.01..=MAX_ROAD_DEPTH_M).contains(&l.thickness_m)
                    && (1.0..=1e6).contains(&l.e_mpa)
                    && (0.0..=1e4).contains(&l.density_kg_m3))
                {
                    return Err(bad(
                        &key,
                        format!(
                            "thickness_m must be 0.01 to {MAX_ROAD_DEPTH_M} m, e_mpa 1 to 1e6 MPa and \
                             density_kg_m3 0 to 1e4, got {}, {} and {}",
                            l.thickness_m, l.e_mpa, l.density_kg_m3
                        ),
                    ));
                }
                // Strength: absent (NaN, elastic methods only) or physical.
                let strength_ok = [
                    (l.cohesion_kpa, 0.0, 1e5),
                    (l.friction_deg, 0.0, 89.0),
                    (l.dilation_deg, 0.0, 89.0),
                ]
                .iter()
                .all(|&(v, lo, hi)| v.is_nan() || (lo..=hi).contains(&v));
                if !strength_ok {
                    return Err(bad(
                        &key,
                        "cohesion_kpa must be 0 to 1e5, friction_deg and dilation_deg 0 to 89 (or absent)"
                            .into(),
                    ));
                }
                // The Mohr-Coulomb road is non-associated with dilation at most friction (seed Tables
                // 5.4-5.5 give half); the FE road refuses more, so replay lost the section's surrogate.
                if l.dilation_deg > l.friction_deg {
                    return Err(bad(
                        &key,
                        format!(
                            "dilation_deg must be at most friction_deg, got {} and {}",
                            l.dilation_deg, l.friction_deg
                        ),
                    ));
                }
                if !(0.0..0.5).contains(&l.poisson) {
                    return Err(bad(&key, "poisson must be in [0, 0.5)".into()));
                }
            }
            if !(0.0..=1e10).contains(&r.layer_damping_ns_per_m) {
                return Err(bad(
                    &format!("road_sections.{name}.layer_damping_ns_per_m"),
                    "must be zero or more".into(),
                ));
            }
            if haulmon_models::pavement::lvs_microstrain(&r.category).is_none() {
                return Err(bad(
                    &format!("road_sections.{name}.category"),
                    format!(
                        "must be I, II or III (seed Table 2.1), got `{}`",
                        r.category
                    ),
                ));
            }
        }
        if self.fleet.is_empty() {
            return Err(bad("fleet", "at least one truck is needed".into()));
        }
        // Every analyzer keeps state per truck: a fleet of 100,000 took 10 GB before an abort (#37).
        if self.fleet.len() > MAX_FLEET {
            return Err(bad(
                "fleet",
                format!(
                    "has {} trucks; at most {MAX_FLEET} (a few hundred is a large mine)",
                    self.fleet.len()
                ),
            ));
        }
        for (truck, model) in &self.fleet {
            if !self.truck_models.contains_key(model) {
                return Err(bad(
                    &format!("fleet.{truck}"),
                    format!(
                        "unknown truck model `{model}` (known: {})",
                        self.truck_models
                            .keys()
                            .cloned()
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }
}
