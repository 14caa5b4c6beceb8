//! The event bus between what produces events (the engine's alerts, work-order changes, segment reports)
//! and the event streams: one bounded history that every stream reads from, so that a client that
//! reconnects with `Last-Event-ID` gets what it missed instead of a gap, and a slow client catches up
//! from the same events.
//!
//! The history is held once, whatever the number of streams: a stream holds a cursor into it (the number
//! of the next event it must send) and takes one event at a time, as fast as its client reads. A stream
//! whose cursor fell off the history (its client read slower than events arrived, for longer than the
//! history holds) is told to reload (`resync`) instead of getting a copy. Memory is the history plus what
//! each connection's writes buffer, never a copy of the history per stream.
//!
//! Event ids are `EPOCH-N`: EPOCH is the bus's start (Unix ms), N counts from 1. A restarted server has a
//! new epoch, so an id from before the restart is recognised as such and not compared with new ones.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, PoisonError};

use tokio::sync::watch;

/// One event as the stream sends it: `id: EPOCH-N`, `event: KIND`, `data: DATA` (one line of JSON).
#[derive(Debug)]
pub struct Event {
    pub n: u64,
    pub kind: &'static str,
    pub data: String,
}

/// Where a new stream starts.
#[derive(Debug, PartialEq, Eq)]
pub enum Resume {
    /// A fresh client: no history, just what comes next.
    Fresh,
    /// A reconnect whose missed events are all still held: the stream's cursor is at the first of them.
    Missed,
    /// The client's last id is from another epoch or older than the history: it must reload.
    TooOld,
}

/// A new stream's start: its cursor (the next event it must send), what it resumes, the last event
/// number before the subscription, and the signal of new events.
pub struct Subscription {
    pub cursor: u64,
    pub resume: Resume,
    pub last: u64,
    pub published: watch::Receiver<u64>,
}

/// What a stream's cursor finds in the history.
#[derive(Debug)]
pub enum At {
    /// The event at the cursor.
    Event(Arc<Event>),
    /// Not published yet: wait for [`Subscription::published`] to pass the cursor.
    Ahead,
    /// No longer held (the stream fell behind by more than the history): reload; `next` is the number
    /// the stream goes on from.
    Gone { next: u64 },
}

struct History {
    next: u64,
    /// Events `next - events.len()` to `next - 1`, in order.
    events: VecDeque<Arc<Event>>,
    cap: usize,
}

impl History {
    fn first(&self) -> u64 {
        self.next - self.events.len() as u64
    }
}

pub struct Bus {
    epoch: u64,
    history: Mutex<History>,
    /// The number of the last event published (0 before the first): streams wait on it.
    published: watch::Sender<u64>,
}

impl Bus {
    pub fn new(history: usize, epoch_ms: u64) -> Bus {
        Bus {
            epoch: epoch_ms,
            history: Mutex::new(History {
                next: 1,
                events: VecDeque::new(),
                cap: history.max(1),
            }),
            published: watch::Sender::new(0),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, History> {
        // The history stays consistent under any panic (a push and a pop), so a poisoned lock is usable.
        self.history.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Keep an event for every stream and wake the streams waiting for it. Never blocks on a slow
    /// client: streams read the history at their own pace.
    pub fn publish(&self, kind: &'static str, data: String) -> u64 {
        let mut h = self.lock();
        let n = h.next;
        h.next += 1;
        if h.events.len() == h.cap {
            h.events.pop_front();
        }
        h.events.push_back(Arc::new(Event { n, kind, data }));
        drop(h);
        // Numbers only grow: a late store of an older number never hides a newer one.
        self.published.send_modify(|last| *last = (*last).max(n));
        n
    }

    pub fn id(&self, n: u64) -> String {
        format!("{}-{n}", self.epoch)
    }

    /// Start a stream at what comes next or, for `last_event_id` (the header a reconnecting
    /// EventSource sends), at the first event the client missed.
    pub fn subscribe(&self, last_event_id: Option<&str>) -> Subscription {
        let h = self.lock();
        let last = h.next - 1;
        let from = last_event_id.map(|id| self.parse_id(id));
        let (cursor, resume) = match from {
            None => (h.next, Resume::Fresh),
            // From this bus, not from the future, and every event after it still held.
            Some(Some(n)) if n < h.next && n + 1 >= h.first() => (n + 1, Resume::Missed),
            Some(_) => (h.next, Resume::TooOld),
        };
        Subscription {
            cursor,
            resume,
            last,
            published: self.published.subscribe(),
        }
    }

    /// The event numbered `n`, if published and still held.
    pub fn at(&self, n: u64) -> At {
        let h = self.lock();
        if n >= h.next {
            return At::Ahead;
        }
        match n.checked_sub(h.first()) {
            Some(i) => At::Event(h.events[i as usize].clone()),
            None => At::Gone { next: h.next },
        }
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

    /// The numbers a stream at `cursor` reads until it is level with the bus.
    fn read(bus: &Bus, mut cursor: u64) -> Vec<u64> {
        let mut seen = Vec::new();
        while let At::Event(e) = bus.at(cursor) {
            seen.push(e.n);
            cursor = e.n + 1;
        }
        seen
    }

    #[test]
    fn a_reconnect_gets_exactly_what_it_missed_or_is_told_to_reload() {
        let bus = Bus::new(3, 1700);
        let live = bus.subscribe(None);
        assert_eq!(
            (live.cursor, live.last, &live.resume),
            (1, 0, &Resume::Fresh)
        );
        for i in 0..5 {
            bus.publish("alert", format!("{{\"i\":{i}}}"));
        }
        assert_eq!(*live.published.borrow(), 5);
        // History holds 3..=5: after 2 all of it, after 4 only 5, after 5 nothing.
        for (id, want) in [
            ("1700-2", vec![3, 4, 5]),
            ("1700-4", vec![5]),
            ("1700-5", vec![]),
        ] {
            let sub = bus.subscribe(Some(id));
            assert_eq!(sub.resume, Resume::Missed, "{id}");
            assert_eq!(read(&bus, sub.cursor), want, "{id}");
        }
        // Older than the history, another epoch, the future or garbage: reload, from what comes next.
        for id in ["1700-1", "1699-4", "1700-9", "x", "1700-"] {
            let sub = bus.subscribe(Some(id));
            assert_eq!((sub.resume, sub.cursor), (Resume::TooOld, 6), "{id}");
        }
        // The fresh stream that read nothing fell off the history: it is told where to go on from.
        assert!(matches!(bus.at(live.cursor), At::Gone { next: 6 }));
        assert!(matches!(bus.at(6), At::Ahead));
        assert_eq!(bus.id(5), "1700-5");
    }
}
