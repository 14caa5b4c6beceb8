//! The event bus between what produces events (the engine's alerts, work-order changes, segment reports)
//! and the event streams: a broadcast channel for the live path and a bounded history, so that a client
//! that reconnects with `Last-Event-ID` gets what it missed instead of a gap.
//!
//! Event ids are `EPOCH-N`: EPOCH is the bus's start (Unix ms), N counts from 1. A restarted server has a
//! new epoch, so an id from before the restart is recognised as such and not compared with new ones.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, PoisonError};

use tokio::sync::broadcast;

/// One event as the stream sends it: `id: EPOCH-N`, `event: KIND`, `data: DATA` (one line of JSON).
#[derive(Debug)]
pub struct Event {
    pub n: u64,
    pub kind: &'static str,
    pub data: String,
}

/// Where a reconnecting client resumes.
#[derive(Debug)]
pub enum Resume {
    /// A fresh client: no history, just what comes next.
    Fresh,
    /// The events after the client's last id, all still held.
    Missed(Vec<Arc<Event>>),
    /// The client's last id is from another epoch or older than the history: it must reload.
    TooOld,
}

/// A new stream's start: the live channel, what to send first, and the last event number before it.
pub struct Subscription {
    pub rx: broadcast::Receiver<Arc<Event>>,
    pub resume: Resume,
    pub last: u64,
}

struct History {
    next: u64,
    events: VecDeque<Arc<Event>>,
    cap: usize,
}

pub struct Bus {
    epoch: u64,
    history: Mutex<History>,
    tx: broadcast::Sender<Arc<Event>>,
}

/// Events a slow stream may fall behind the live channel before it catches up from the history.
const CHANNEL: usize = 1024;

impl Bus {
    pub fn new(history: usize, epoch_ms: u64) -> Bus {
        let (tx, _) = broadcast::channel(CHANNEL);
        Bus {
            epoch: epoch_ms,
            history: Mutex::new(History {
                next: 1,
                events: VecDeque::new(),
                cap: history.max(1),
            }),
            tx,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, History> {
        // The history stays consistent under any panic (a push and a pop), so a poisoned lock is usable.
        self.history.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Send an event to every stream and keep it for reconnects. Never blocks on a slow client.
    pub fn publish(&self, kind: &'static str, data: String) -> u64 {
        let mut h = self.lock();
        let n = h.next;
        h.next += 1;
        let e = Arc::new(Event { n, kind, data });
        if h.events.len() == h.cap {
            h.events.pop_front();
        }
        h.events.push_back(e.clone());
        // Under the lock, so that a subscriber's history and its channel neither overlap nor leave a gap.
        let _ = self.tx.send(e);
        n
    }

    pub fn id(&self, n: u64) -> String {
        format!("{}-{n}", self.epoch)
    }

    /// The number of the last event sent (0 before the first).
    pub fn last(&self) -> u64 {
        self.lock().next - 1
    }

    /// Subscribe to what comes next and, for `last_event_id` (the header a reconnecting EventSource
    /// sends), what the client missed.
    pub fn subscribe(&self, last_event_id: Option<&str>) -> Subscription {
        let h = self.lock();
        let rx = self.tx.subscribe();
        let resume = match last_event_id {
            None => Resume::Fresh,
            Some(id) => match self.parse_id(id) {
                Some(n) => Self::after(&h, n).map_or(Resume::TooOld, Resume::Missed),
                None => Resume::TooOld,
            },
        };
        Subscription {
            rx,
            resume,
            last: h.next - 1,
        }
    }

    /// The held events after number `n`; None when the history no longer reaches back to it.
    pub fn since(&self, n: u64) -> Option<Vec<Arc<Event>>> {
        Self::after(&self.lock(), n)
    }

    fn after(h: &History, n: u64) -> Option<Vec<Arc<Event>>> {
        if n >= h.next {
            return None; // from the future: not an id of this bus
        }
        let first = h.events.front().map_or(h.next, |e| e.n);
        if n + 1 < first {
            return None;
        }
        Some(h.events.iter().filter(|e| e.n > n).cloned().collect())
    }

    fn parse_id(&self, id: &str) -> Option<u64> {
        let (epoch, n) = id.trim().split_once('-')?;
        (epoch.parse::<u64>().ok()? == self.epoch).then_some(())?;
        n.parse().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbers(r: &Resume) -> Vec<u64> {
        match r {
            Resume::Missed(v) => v.iter().map(|e| e.n).collect(),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_reconnect_gets_exactly_what_it_missed_or_is_told_to_reload() {
        let bus = Bus::new(3, 1700);
        let mut live = bus.subscribe(None).rx;
        for i in 0..5 {
            bus.publish("alert", format!("{{\"i\":{i}}}"));
        }
        assert_eq!(live.try_recv().unwrap().n, 1);
        // History holds 3..=5: after 2 all of it, after 4 only 5, after 5 nothing.
        assert_eq!(
            numbers(&bus.subscribe(Some("1700-2")).resume),
            vec![3, 4, 5]
        );
        assert_eq!(numbers(&bus.subscribe(Some("1700-4")).resume), vec![5]);
        assert_eq!(
            numbers(&bus.subscribe(Some("1700-5")).resume),
            Vec::<u64>::new()
        );
        // Older than the history, another epoch, the future or garbage: reload.
        for id in ["1700-1", "1699-4", "1700-9", "x", "1700-"] {
            assert!(
                matches!(bus.subscribe(Some(id)).resume, Resume::TooOld),
                "{id}"
            );
        }
        assert_eq!(bus.id(5), "1700-5");
        assert_eq!(bus.last(), 5);
    }
}
