//! The delivery protocol's daemon side (docs/LIVE.md, "Delivery"): each batch's header judged against
//! what its publisher should send next, the runs of restarted publishers, and the bounded book of
//! publishers known. Pure bookkeeping, without I/O: the batch path ([`crate::batch`]) acts on it.

use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};

use crate::BatchHeader;
use haulmon_core::config::Config;
use haulmon_core::sample::StrutSample;

/// Per-publisher sequence tracking: the next batch number and sample count each publisher should send.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub(super) struct Expect {
    pub(super) seq: u64,
    pub(super) samples_before: u64,
}

/// A sequence gap larger than this many batches is not a loss but a broken or hostile header (at 100
/// batches a second it would be 1.4 years of batches).
pub(super) const MAX_GAP_BATCHES: u64 = 1 << 32;

/// What to do with a batch, judged by its header alone before anything of it is taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Verdict {
    /// The next batch, or one after an honest gap: check, journal, analyse.
    Take,
    /// A batch the journal already holds, sent again (after either side restarted): skipped, and the
    /// receipt repeated so the publisher can forget it.
    Duplicate,
    /// Samples are missing before this batch and its publisher says it still keeps batches before it:
    /// skipped, and the publisher asked to resend from the first missing batch (it sends what it kept
    /// from there on).
    AwaitResend,
    /// Broken or hostile: refused whole, no receipt.
    Refuse(&'static str),
}

/// Judge a batch's header against what its publisher should send next (`exp`). Only `Take` changes
/// an expectation: the publisher's real next batch is still judged against the truth.
pub(super) fn judge(exp: Expect, h: &BatchHeader, samples: usize, max_batch: usize) -> Verdict {
    if samples > max_batch {
        return Verdict::Refuse("more samples than live.max_batch_samples");
    }
    if h.seq < exp.seq {
        // A resend of a batch already taken ends where the journal's stream does, or before.
        let end = h.samples_before.checked_add(samples as u64);
        return match end {
            Some(end) if end <= exp.samples_before => Verdict::Duplicate,
            _ => Verdict::Refuse("sequence number repeats or goes back"),
        };
    }
    let batches = h.seq - exp.seq;
    if batches > MAX_GAP_BATCHES || h.seq == u64::MAX {
        return Verdict::Refuse("sequence number jumps impossibly far");
    }
    let Some(missing) = h.samples_before.checked_sub(exp.samples_before) else {
        return Verdict::Refuse("sample count goes back");
    };
    // The batches that never arrived can have held at most max_batch samples each.
    if missing > batches.saturating_mul(max_batch as u64) {
        return Verdict::Refuse("sample count jumps beyond what the missing batches could hold");
    }
    // A publisher that still keeps any batch before this one resends it first: the batches it kept
    // from the first missing one on, or, when its spool overflowed and it forgot the oldest, those it
    // kept after what it forgot. Only the batch at the start of what it keeps is taken after a gap,
    // and the gap written off is then exactly what the publisher forgot.
    if missing > 0 && h.oldest_kept_seq < h.seq {
        return Verdict::AwaitResend;
    }
    Verdict::Take
}

/// A publisher asked to resend is asked again at most this often (the batches already on their way
/// after the first ask would each ask again).
pub(super) const RESEND_ASK_EVERY: Duration = Duration::from_millis(250);

/// A publisher that has not filled a gap this long after the first ask is not going to (it claims to keep
/// batches it does not resend): the next batch is taken and the gap counted as lost, so a broken
/// publisher cannot stall its own stream for good.
pub(super) const RESEND_PATIENCE: Duration = Duration::from_secs(10);

/// An open resend request.
#[derive(Debug, Clone, Copy)]
pub(super) struct ResendAsk {
    pub(super) from_seq: u64,
    pub(super) first: Instant,
    pub(super) last: Instant,
}

/// During a long drain, receipts go out (after a journal sync) at least every this many batches.
pub(super) const RECEIPT_EVERY_BATCHES: usize = 64;

/// Each stable publisher's current run (docs/LIVE.md, "Delivery"): a publisher restarted with
/// `--resume` is a new run of the same publisher, under the same key.
#[derive(Debug, Default)]
pub(super) struct Runs {
    /// The iceoryx2 port of each publisher's current run.
    pub(super) ports: HashMap<u128, u128>,
    /// Publishers whose new run has said hello and had no samples taken yet.
    pub(super) restarted: HashSet<u128>,
}

impl Runs {
    /// Whether a stable publisher's batch comes from its current run. A hello (an empty batch 0) from
    /// another iceoryx2 port than the last one is a restart: that port becomes the current run, and
    /// what the previous run's port still had in the buffer is dropped (counted as stale), since the
    /// new run sends everything after the receipt it got.
    pub(super) fn admit(
        &mut self,
        publisher: u128,
        port: u128,
        header: &BatchHeader,
        samples: &[StrutSample],
    ) -> bool {
        let hello = header.seq == 0 && samples.is_empty() && header.flags == 0;
        match self.ports.get(&publisher) {
            Some(&current) if current == port => true,
            Some(_) if !hello => {
                tracing::debug!(
                    publisher = %format_args!("{publisher:032x}"),
                    seq = header.seq,
                    "batch of a publisher's previous run, after the new run said hello: dropped"
                );
                false
            }
            known => {
                if hello && known.is_some() {
                    tracing::info!(
                        publisher = %format_args!("{publisher:032x}"),
                        "publisher restarted: its new run replaces the previous one"
                    );
                }
                self.ports.insert(publisher, port);
                if hello {
                    self.restarted.insert(publisher);
                }
                true
            }
        }
    }

    /// A restarted run goes on from the receipt answering its hello, which can be older than what its
    /// predecessor's last batches, still in the buffer then, brought. It cuts the rest of the log into
    /// other batches and numbers them on from that receipt: the same samples at the same places
    /// (`samples_before`), in other batches. So its first batch that brings anything new has the head
    /// the journal holds skipped (the count returned), and its numbering is followed from there (the
    /// expectation returned). A run that has had samples taken since its hello gets no such leeway.
    pub(super) fn rebase(
        &self,
        publisher: u128,
        exp: Expect,
        h: &BatchHeader,
        n: usize,
    ) -> (usize, Expect) {
        let end = h.samples_before.saturating_add(n as u64);
        if self.restarted.contains(&publisher)
            && h.samples_before <= exp.samples_before
            && end > exp.samples_before
        {
            let skip = (exp.samples_before - h.samples_before) as usize;
            (skip, Expect { seq: h.seq, ..exp })
        } else {
            (0, exp)
        }
    }
}

/// When each publisher last sent, so that the per-publisher state (sequence, receipts, resend requests,
/// trucks, runs) stays bounded: a sender that keeps changing its stable id, or publishers without one
/// (keyed by their iceoryx2 port, new at every start), would otherwise add keys forever.
/// `live.max_known_publishers` are kept; a new one past that takes the place of the one idle longest, if it
/// has been idle for `live.publisher_forget_hours`, and is refused otherwise (nothing known is lost).
pub(super) struct PublisherBook {
    last_seen: HashMap<u128, Instant>,
    max: usize,
    forget_after: Duration,
}

/// What [`PublisherBook::admit`] decided for a batch.
#[derive(Debug, PartialEq, Eq)]
pub(super) enum Admission {
    /// Known, or there is room.
    Taken,
    /// Taken in the place of this publisher, idle long enough: forget its state.
    Replaces(u128),
    /// No room: the batch is refused (no receipt; the publisher keeps it).
    Full,
}

impl PublisherBook {
    pub(super) fn new(config: &Config) -> PublisherBook {
        PublisherBook {
            last_seen: HashMap::new(),
            max: config.live.max_known_publishers,
            forget_after: Duration::from_secs_f64(config.live.publisher_forget_hours * 3_600.0),
        }
    }

    /// Publishers known from before this start (the snapshot and the journal), as seen `now`: they
    /// keep their state, and count against the cap.
    pub(super) fn seed(&mut self, publishers: impl IntoIterator<Item = u128>, now: Instant) {
        for p in publishers {
            self.last_seen.entry(p).or_insert(now);
        }
    }

    pub(super) fn admit(&mut self, publisher: u128, now: Instant) -> Admission {
        if let Some(seen) = self.last_seen.get_mut(&publisher) {
            *seen = now;
            return Admission::Taken;
        }
        if self.last_seen.len() < self.max {
            self.last_seen.insert(publisher, now);
            return Admission::Taken;
        }
        let idlest = self
            .last_seen
            .iter()
            .min_by_key(|(_, &t)| t)
            .map(|(&p, &t)| (p, t));
        match idlest {
            Some((p, t)) if now.saturating_duration_since(t) >= self.forget_after => {
                self.last_seen.remove(&p);
                self.last_seen.insert(publisher, now);
                Admission::Replaces(p)
            }
            _ => Admission::Full,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The per-publisher state is bounded: past `max_known_publishers` a new publisher replaces the one idle
    /// longest once that has been idle for the forget time, and is refused before; known ones always
    /// pass.
    #[test]
    fn publishers_past_the_cap_replace_the_idlest_or_are_refused() {
        let mut book = PublisherBook {
            last_seen: HashMap::new(),
            max: 2,
            forget_after: Duration::from_secs(3_600),
        };
        let t0 = Instant::now();
        assert_eq!(book.admit(1, t0), Admission::Taken);
        assert_eq!(
            book.admit(2, t0 + Duration::from_secs(10)),
            Admission::Taken
        );
        assert_eq!(book.admit(3, t0 + Duration::from_secs(20)), Admission::Full);
        assert_eq!(
            book.admit(1, t0 + Duration::from_secs(30)),
            Admission::Taken
        );
        // Publisher 2 is now the idlest; once idle for the hour, 3 takes its place.
        let later = t0 + Duration::from_secs(10 + 3_600);
        assert_eq!(book.admit(3, later), Admission::Replaces(2));
        assert_eq!(book.admit(2, later), Admission::Full);
        assert_eq!(book.last_seen.len(), 2);
        // Publishers restored at a start count against the cap: a new one waits for one to go idle.
        let mut restarted = PublisherBook {
            last_seen: HashMap::new(),
            max: 2,
            forget_after: Duration::from_secs(3_600),
        };
        restarted.seed([1, 3], t0);
        assert_eq!(restarted.admit(4, t0), Admission::Full);
        assert_eq!(
            restarted.admit(3, t0 + Duration::from_secs(10)),
            Admission::Taken
        );
        assert_eq!(
            restarted.admit(4, t0 + Duration::from_secs(3_600)),
            Admission::Replaces(1)
        );
    }
    /// A header from a publisher that keeps no batch before this one.
    fn header(seq: u64, samples_before: u64) -> BatchHeader {
        BatchHeader {
            seq,
            samples_before,
            oldest_kept_seq: seq,
            ..Default::default()
        }
    }

    /// 8111aae took these, and its counters went wrong (a drop of 18446744073709551614 samples, a
    /// counter going backwards, duplicate gap ids) or its memory grew (a 1,000,000-sample batch).
    #[test]
    fn hostile_headers_are_refused_and_honest_gaps_are_not() {
        let exp = Expect {
            seq: 10,
            samples_before: 2_560,
        };
        let verdict = |h: BatchHeader, n: usize| judge(exp, &h, n, 4096);
        // The next batch, and an honest gap of 3 batches (up to 3 × 4096 samples never arrived).
        assert_eq!(verdict(header(10, 2_560), 256), Verdict::Take);
        assert_eq!(verdict(header(13, 2_560 + 768), 256), Verdict::Take);
        assert_eq!(verdict(header(13, 2_560 + 3 * 4096), 0), Verdict::Take);
        for (h, n, why) in [
            // A repeated number whose samples run past what was taken: no resend, a lie.
            (header(9, 2_560), 1, "repeats or goes back"),
            (header(3, 2_500), 256, "repeats or goes back"),
            (header(9, u64::MAX - 5), 256, "repeats or goes back"),
            (header(u64::MAX, 2_816), 256, "jumps impossibly far"),
            (header(u64::MAX - 1, 2_816), 256, "jumps impossibly far"),
            (header(11, 100), 256, "sample count goes back"),
            (
                header(10, u64::MAX - 5),
                256,
                "beyond what the missing batches",
            ),
            (
                header(11, 2_560 + 4097),
                256,
                "beyond what the missing batches",
            ),
            (header(10, 2_560), 1_000_000, "max_batch_samples"),
        ] {
            let got = verdict(h, n);
            assert!(
                matches!(got, Verdict::Refuse(g) if g.contains(why)),
                "{h:?}: {got:?}"
            );
        }
    }

    /// Acknowledged delivery: what the journal holds is skipped when sent again, and a gap whose
    /// batches the publisher still keeps is filled by a resend instead of counted as a loss.
    #[test]
    fn resends_are_skipped_and_kept_gaps_wait_for_them() {
        let exp = Expect {
            seq: 10,
            samples_before: 2_560,
        };
        let verdict = |h: BatchHeader, n: usize| judge(exp, &h, n, 4096);
        // Batches 3 and 9 again, as a publisher resends them after a restart.
        assert_eq!(verdict(header(9, 2_304), 256), Verdict::Duplicate);
        assert_eq!(verdict(header(3, 768), 256), Verdict::Duplicate);
        // The publisher's hello: an empty batch 0.
        assert_eq!(verdict(header(0, 0), 0), Verdict::Duplicate);
        // Batch 12 arrives first; 10 and 11 are missing but still kept from batch 8 on: wait for them.
        let kept_from = |seq, h: BatchHeader| BatchHeader {
            oldest_kept_seq: seq,
            ..h
        };
        assert_eq!(
            verdict(kept_from(8, header(12, 2_560 + 512)), 256),
            Verdict::AwaitResend
        );
        assert_eq!(
            verdict(kept_from(10, header(12, 2_560 + 512)), 256),
            Verdict::AwaitResend
        );
        // Kept only from 11: batch 10 is gone for good, but 11 is still kept. At 0bddbb9 batch 12 was
        // taken and the gap written off with batch 11 in it, which its publisher still held: the
        // receipt then covered samples the journal never got. Batch 11 is asked for first, and taken
        // when it comes, with batch 10 alone counted lost.
        assert_eq!(
            verdict(kept_from(11, header(12, 2_560 + 512)), 256),
            Verdict::AwaitResend
        );
        assert_eq!(
            verdict(kept_from(11, header(11, 2_560 + 256)), 256),
            Verdict::Take
        );
        // Missing batches that held no samples (empty ones, never kept) are no loss to wait for.
        assert_eq!(verdict(kept_from(0, header(12, 2_560)), 256), Verdict::Take);
    }

    /// The restart of a publisher with `--resume` while its previous run's last batches were still in
    /// the daemon's buffer (found by scripts/restart_soak.sh at 100,000 samples/s): the daemon took
    /// those (to seq 50279), the new run resumed from the older receipt and sent seq 50208 with other
    /// batch edges, each refused as going back, and the publisher stalled until its spool overflowed.
    /// Now the new run's hello makes it the current run, the old run's leftovers are dropped, and its
    /// first batch has the head the journal holds skipped.
    #[test]
    fn a_restarted_run_replaces_the_previous_one_mid_buffer() {
        let (old_port, new_port, key) = (7u128, 8u128, 42u128);
        let mut runs = Runs::default();
        let batch = |seq: u64, before: u64| BatchHeader {
            publisher_id: 42,
            ..header(seq, before)
        };
        let hundred = vec![StrutSample::default(); 100];
        assert!(runs.admit(key, old_port, &batch(50278, 5_660_321), &hundred));
        // What the old run's batches brought: 100 samples past the receipt of 5,660,421.
        let exp = Expect {
            seq: 50279,
            samples_before: 5_660_521,
        };
        let resumed = batch(50208, 5_660_421);
        assert!(
            matches!(judge(exp, &resumed, 256, 4096), Verdict::Refuse(_)),
            "judged as one run"
        );
        assert!(runs.admit(key, new_port, &batch(0, 0), &[]), "the hello");
        assert!(
            !runs.admit(key, old_port, &batch(50279, 5_660_521), &hundred),
            "the old run's leftover"
        );
        assert!(runs.admit(key, new_port, &resumed, &[]));
        let (skip, rebased) = runs.rebase(key, exp, &resumed, 256);
        assert_eq!(skip, 100);
        let tail = BatchHeader {
            samples_before: resumed.samples_before + 100,
            ..resumed
        };
        assert_eq!(judge(rebased, &tail, 156, 4096), Verdict::Take);
        // Once the new run has had samples taken, it is judged strictly again.
        runs.restarted.remove(&key);
        assert_eq!(runs.rebase(key, exp, &resumed, 256), (0, exp));
    }
}
