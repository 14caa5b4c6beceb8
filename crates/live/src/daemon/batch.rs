//! One batch's way in: its header judged, its samples checked, journaled (accepted), analysed, and the
//! receipts that follow each journal sync. The order of these steps is what makes a crash safe
//! (docs/LIVE.md, "Delivery").

use std::path::Path;
use std::time::{Duration, Instant};

use super::delivery::{judge, Admission, ResendAsk, Verdict, RESEND_ASK_EVERY, RESEND_PATIENCE};
use super::state::{AlertPublisher, State};
use crate::journal::{BlockMeta, Journal};
use crate::{BatchHeader, LiveError};
use haulmon_core::sample::StrutSample;
use haulmon_ingest::RejectedRow;

impl State {
    /// Note a batch's place in its publisher's sequence; a gap means batches that never arrived, and
    /// its record (also in ingest_gaps.jsonl) is returned for the alerts service.
    pub(super) fn track_sequence(
        &mut self,
        publisher: u128,
        meta: &BlockMeta,
        n: usize,
        live: bool,
    ) -> Option<serde_json::Value> {
        let mut found = None;
        let exp = self.expect.entry(publisher).or_default();
        // A gap of batches without samples (empty batches, which are not journaled) loses nothing.
        let lost = meta.samples_before > exp.samples_before;
        if meta.seq > exp.seq && live && lost {
            let batches = meta.seq - exp.seq;
            let samples = meta.samples_before.saturating_sub(exp.samples_before);
            self.metrics.dropped_batches.inc_by(batches);
            self.metrics.dropped_samples.inc_by(samples);
            self.metrics.publisher_dropped(publisher, samples);
            tracing::warn!(
                publisher = format!("{publisher:032x}"),
                batches,
                samples,
                "samples never arrived (subscriber buffer overflow, or sent while the daemon was down)"
            );
            let gap = serde_json::json!({
                "id": format!("{}-ingest_gap-{publisher:032x}-{}", self.config.site_id, exp.seq),
                "kind": "ingest_gap",
                "severity": "warning",
                "site": self.config.site_id,
                "service": self.service,
                "publisher": format!("{publisher:032x}"),
                "first_missing_batch": exp.seq,
                "batches": batches,
                "samples": samples,
                "detected": haulmon_core::time::format_utc_ms(
                    (crate::unix_ns() / 1_000_000) as i64
                ),
            });
            // A full disk holds the line for the next flush (each gap and housekeeping tick).
            match self
                .ingest_gaps
                .write(&gap)
                .and_then(|()| self.ingest_gaps.flush())
            {
                Ok(()) => self.writes.succeeded("ingest_gaps"),
                Err(e) => self.writes.failed(
                    "ingest_gaps",
                    &format!("ingest_gaps.jsonl: {e}"),
                    "the line waits in memory for the next try",
                ),
            }
            if let Some(feed) = &self.feed {
                feed.publish("ingest_gap", gap.to_string());
            }
            found = Some(gap);
        }
        exp.seq = meta.seq + 1;
        exp.samples_before = meta.samples_before + n as u64;
        found
    }

    /// One batch from a publisher (by its [`crate::publisher_key`]): judge its header, then check,
    /// journal, analyse. Owes the publisher a receipt unless the batch was refused.
    pub(super) fn on_batch(
        &mut self,
        publisher: u128,
        port: u128,
        header: &BatchHeader,
        samples: &[StrutSample],
        journal: &mut Journal,
        alerts_out: &AlertPublisher,
    ) -> Result<(), LiveError> {
        match self.publishers.admit(publisher, Instant::now()) {
            Admission::Taken => {}
            Admission::Replaces(idle) => {
                tracing::warn!(
                    forgotten = %format_args!("{idle:032x}"),
                    publisher = %format_args!("{publisher:032x}"),
                    "live.max_known_publishers reached: the publisher idle longest is forgotten"
                );
                self.forget_publisher(idle);
                self.metrics.publishers_forgotten.inc();
            }
            Admission::Full => {
                tracing::warn!(
                    publisher = %format_args!("{publisher:032x}"),
                    "batch refused: live.max_known_publishers publishers are known and none has been idle \
                     for live.publisher_forget_hours"
                );
                self.metrics.rejected_batches.inc();
                return Ok(());
            }
        }
        if header.publisher_id != 0 && !self.runs.admit(publisher, port, header, samples) {
            self.metrics.stale_batches.inc();
            return Ok(());
        }
        let exp = self.expect.get(&publisher).copied().unwrap_or_default();
        let (skip, exp) = self.runs.rebase(publisher, exp, header, samples.len());
        let rebased = BatchHeader {
            samples_before: header.samples_before + skip as u64,
            ..*header
        };
        let (header, samples) = (&rebased, &samples[skip..]);
        let _span = tracing::debug_span!(
            "batch",
            publisher = %format_args!("{publisher:032x}"),
            seq = header.seq,
            samples = samples.len()
        )
        .entered();
        let received_ns = crate::unix_ns();
        let t0 = Instant::now();
        let m = &self.metrics;
        // Judged before anything is counted as received: received = accepted + rejected samples.
        let max_batch = self.config.live.max_batch_samples;
        match judge(exp, header, samples.len(), max_batch) {
            Verdict::Take => {
                if !samples.is_empty() {
                    self.runs.restarted.remove(&publisher);
                }
            }
            Verdict::Duplicate => {
                m.duplicate_batches.inc();
                self.receipts_due.entry(publisher).or_insert(false);
                return Ok(());
            }
            Verdict::AwaitResend => {
                let now = Instant::now();
                let ask = self
                    .resend_asked
                    .get(&publisher)
                    .copied()
                    .filter(|a| a.from_seq == exp.seq);
                // While the journal refuses writes, a resend could not be taken anyway: ask once per
                // housekeeping tick, to find out when it takes them again, and never give up on the
                // publisher for it.
                let ask_every = if self.writes_blocked {
                    RESEND_ASK_EVERY.max(Duration::from_millis(
                        self.config.live.housekeeping_interval_ms,
                    ))
                } else {
                    RESEND_ASK_EVERY
                };
                if !self.writes_blocked
                    && ask.is_some_and(|a| now.duration_since(a.first) >= RESEND_PATIENCE)
                {
                    tracing::warn!(
                        publisher = %format_args!("{publisher:032x}"),
                        from_seq = exp.seq,
                        "the publisher did not resend what it claims to keep: taking the next batch, the gap is lost"
                    );
                    self.resend_asked.remove(&publisher);
                } else {
                    m.awaiting_resend_batches.inc();
                    if ask.is_none_or(|a| now.duration_since(a.last) >= ask_every) {
                        // While writes are refused this repeats every tick: the write fault said it.
                        if self.writes_blocked {
                            tracing::debug!(
                                publisher = %format_args!("{publisher:032x}"),
                                from_seq = exp.seq,
                                "asking for a resend, to see whether the disk takes writes again"
                            );
                        } else {
                            tracing::info!(
                                publisher = %format_args!("{publisher:032x}"),
                                from_seq = exp.seq,
                                seq = header.seq,
                                "batches missing before this one, which the publisher keeps: asking it to resend"
                            );
                        }
                        m.resend_requests.inc();
                        self.resend_asked.insert(
                            publisher,
                            ResendAsk {
                                from_seq: exp.seq,
                                // The patience counts from the first ask the journal could
                                // have answered: asks while it refused writes do not use it up.
                                first: match ask {
                                    Some(a) if !self.writes_blocked => a.first,
                                    _ => now,
                                },
                                last: now,
                            },
                        );
                        self.receipts_due.insert(publisher, true);
                    }
                    return Ok(());
                }
            }
            Verdict::Refuse(problem) => {
                m.rejected_batches.inc();
                tracing::warn!(
                    publisher = %format_args!("{publisher:032x}"),
                    seq = header.seq,
                    samples_before = header.samples_before,
                    samples = samples.len(),
                    expected_seq = exp.seq,
                    "batch refused: {problem}"
                );
                return Ok(());
            }
        }
        let end_of_stream = header.flags & crate::END_OF_STREAM != 0;
        let meta = BlockMeta {
            publisher,
            received: samples.len() as u32,
            seq: header.seq,
            samples_before: header.samples_before,
            end_of_stream,
        };

        // Check every sample, keeping what the checks change undoable until the journal holds the batch.
        let checkpoint = self.order.checkpoint(samples);
        let mut accepted = std::mem::take(&mut self.accepted);
        accepted.clear();
        let mut rejected = Vec::new();
        for (i, s) in samples.iter().enumerate() {
            let verdict = self
                .limits
                .check(s, &self.fleet)
                .and_then(|()| self.order.check(s));
            match verdict {
                Ok(()) => accepted.push(*s),
                Err(reason) => rejected.push((i, reason)),
            }
        }
        // An empty batch holds nothing to keep: its place in the sequence is kept in memory only (after a
        // restart, the gap it leaves has no samples and is no loss). The end of a stream is kept: a
        // rebuild must close the same events at the same place. A batch all of whose samples were
        // rejected is kept too: its sequence number is part of the record.
        let keep = !samples.is_empty() || end_of_stream;
        if keep {
            // Alerts or rejected rows an earlier batch could not write yet (a full disk) go first: while
            // any wait, no batch is taken, so what waits in memory stays one batch's worth.
            let taken = self
                .engine
                .retry_writes()
                .map_err(|f| (f.file, f.error.to_string()))
                .and_then(|()| {
                    self.append(journal, publisher, header, samples.len(), &accepted)
                        .map_err(|e| ("journal", e.to_string()))
                });
            if let Err((file, e)) = taken {
                // Not taken: no receipt, no count, the checks undone. The publisher keeps the batch and
                // resends it when asked; the daemon asks again at each housekeeping tick until the
                // files take writes again.
                self.order.roll_back(checkpoint);
                self.accepted = accepted;
                self.writes.failed(
                    file,
                    &e,
                    "taking no batch until it takes writes again (the publishers keep them)",
                );
                self.writes_blocked = true;
                return Ok(());
            }
            if self.writes_blocked {
                self.writes.succeeded("journal");
                self.writes.succeeded("alerts");
                self.writes.succeeded("rejected");
                tracing::info!("the files take writes again: taking batches");
                self.writes_blocked = false;
            }
        }

        // Taken: count it, note its place in the sequence, keep the rejected samples.
        self.receipts_due.entry(publisher).or_insert(false);
        m.received_batches.inc_by(1);
        m.received_samples.inc_by(samples.len() as u64);
        m.transport
            .observe_ns(received_ns.saturating_sub(header.sent_unix_ns));
        if let Some(gap) = self.track_sequence(publisher, &meta, samples.len(), true) {
            alerts_out.send_line(&serde_json::to_vec(&gap).expect("gap serialises"));
        }
        self.metrics
            .publisher_samples(publisher, samples.len() as u64);
        for (i, reason) in rejected.drain(..) {
            self.metrics.rejected_samples.inc_by(1);
            // Only a sample that passed the value checks has a truck of the fleet.
            let sample = matches!(
                reason,
                haulmon_ingest::RejectReason::TimeBackwards { .. }
                    | haulmon_ingest::RejectReason::TimeJump { .. }
                    | haulmon_ingest::RejectReason::Duplicate
            )
            .then_some(samples[i]);
            let row = RejectedRow {
                file: format!("iceoryx2:{}/{publisher:032x}", self.service).into(),
                line: header.samples_before + i as u64 + 1,
                sample,
                reason,
                raw: raw_sample(&samples[i]),
            };
            self.engine.reject(&row)?;
        }
        if accepted.len() < samples.len() {
            self.engine.flush_rejected()?;
        }
        if !keep {
            self.accepted = accepted;
            return Ok(());
        }
        let journaled = self.journal_base + journal.samples;
        crate::metrics::raise_to(&self.metrics.journal_samples, journaled);
        if let Some(n) = self.failpoint.abort_after_journal {
            if journaled >= n {
                tracing::error!("HAULMON_FAILPOINT reached: aborting after the journal write");
                std::process::abort();
            }
        }
        self.note_trucks(publisher, &accepted);
        self.learn_roads(journaled - accepted.len() as u64, &accepted, true);
        let mut result = self.analyse(&accepted, Some(header.sent_unix_ns), Some(alerts_out));
        if end_of_stream && result.is_ok() {
            result = self.end_stream(publisher, Some(alerts_out));
        }
        self.metrics.accepted_samples.inc_by(accepted.len() as u64);
        self.accepted = accepted;
        self.take_write_faults();
        self.metrics
            .processing
            .observe_ns(t0.elapsed().as_nanos() as u64);
        result
    }

    /// Append a batch's block to the journal (`HAULMON_FAILPOINT=journal-full-while:PATH` makes the
    /// append fail as a full disk would while PATH exists).
    fn append(
        &self,
        journal: &mut Journal,
        publisher: u128,
        header: &BatchHeader,
        received: usize,
        accepted: &[StrutSample],
    ) -> Result<(), LiveError> {
        if self
            .failpoint
            .journal_full_while
            .as_deref()
            .is_some_and(Path::exists)
        {
            return Err(LiveError::Io(format!(
                "journal: cannot append: {} (HAULMON_FAILPOINT)",
                std::io::Error::from_raw_os_error(28)
            )));
        }
        journal.append(publisher, header, received, accepted)
    }

    /// Sync the journal, then send the receipts owed: a receipt never confirms what a power cut could
    /// still take. One sync covers every batch since the last (group commit).
    pub(super) fn confirm(
        &mut self,
        journal: &mut Journal,
        alerts_out: &AlertPublisher,
    ) -> Result<(), LiveError> {
        self.publish_unpublished(alerts_out);
        if self.receipts_due.is_empty() {
            return Ok(());
        }
        if let Err(e) = journal.sync() {
            // No receipt for what may not be on disk: they stay owed, and the publishers keep the
            // batches, until a sync succeeds.
            self.writes.failed(
                "journal",
                &e,
                "no receipt until a journal sync succeeds (the publishers keep the batches)",
            );
            return Ok(());
        }
        for (publisher, resend) in self.receipts_due.drain() {
            let exp = self.expect.get(&publisher).copied().unwrap_or_default();
            alerts_out.receipt(crate::Progress {
                publisher_hi: (publisher >> 64) as u64,
                publisher_lo: publisher as u64,
                samples_through: exp.samples_before,
                next_seq: exp.seq,
                resend: resend as u64,
            });
        }
        Ok(())
    }
}

/// The sample's fields, for rejected.csv's `raw` column.
fn raw_sample(s: &StrutSample) -> String {
    format!(
        "time_ms={};truck={};lf={};rf={};lr={};rr={};speed_mps={};payload_t={};load_state={};gear={};position_kind={};pos=({},{},{});service_hours_h={}",
        s.time_ms,
        s.truck,
        s.strut_kpa[0],
        s.strut_kpa[1],
        s.strut_kpa[2],
        s.strut_kpa[3],
        s.speed_mps,
        s.payload_t,
        s.load_state,
        s.gear,
        s.position_kind,
        s.pos_a,
        s.pos_b,
        s.pos_c,
        s.service_hours_h
    )
}
