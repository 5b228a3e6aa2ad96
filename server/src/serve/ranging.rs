//! On-demand ranging cycles (DESIGN.md, "POST /api/v1/devices/{id}/fixes").
//!
//! A fix request opens a cycle for its device and queues a ranging request for every anchor
//! that is long-polling (`GET /api/v1/anchors/{id}/ranging-requests`). Echoes uploaded for
//! that device while the cycle is open join it; an anchor counts as answered once it
//! uploaded an echo for the device. The cycle closes when every requested anchor answered
//! or `cycle_s` elapsed; then the core's pipeline turns it into a fix.

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::{Arc, Mutex};

use serde::Serialize;
use tofu_core::replay::cycles::CycleWindow;
use tofu_core::trace::{RangeMeasurement, TofEcho};
use tokio::sync::Notify;

/// An anchor that polled within this long is asked to range, s.
pub const ANCHOR_ACTIVE_S: f64 = 30.0;

/// How far outside a cycle's span an uploaded echo may be stamped and still join it, s:
/// the anchors' clocks against the server's (NTP keeps them within tens of ms). An echo
/// stamped further out was measured in another cycle, or its clock is wrong; it is stored
/// but does not join.
pub const JOIN_SLACK_S: f64 = 1.0;

/// What echoes stamped `lo_s..=hi_s` s from a cycle's span (negative: before its start) say
/// of their anchor's clock: "at least x s ahead of the server's" (all after the span) or
/// "… behind …" (all before it); None when they lie on both sides, which no single clock
/// offset explains. The upload's warning and the failed fix's message both say it.
pub fn clock_offset(lo_s: f64, hi_s: f64) -> Option<String> {
    if lo_s >= 0.0 {
        Some(format!("at least {lo_s:.2} s ahead of the server's"))
    } else if hi_s <= 0.0 {
        Some(format!("at least {:.2} s behind the server's", -hi_s))
    } else {
        None
    }
}

/// What an anchor is asked to do.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct RangingRequest {
    /// Cycle id.
    pub cycle: u64,
    /// Device to range.
    pub device: String,
    /// Cycle start, Unix s.
    pub t_start: f64,
    /// Range until, Unix s.
    pub t_end: f64,
}

/// A cycle in progress.
#[derive(Debug)]
pub struct OpenCycle {
    /// Cycle id.
    pub id: u64,
    /// Start, Unix s.
    pub t_start: f64,
    /// Deadline, Unix s.
    pub t_end: f64,
    /// Real anchors asked.
    pub expected: HashSet<String>,
    /// Real anchors that answered.
    pub answered: HashSet<String>,
    /// Echoes (Unix time) the fix uses: virtual ones, and uploaded ones once stored.
    pub echoes: Vec<(f64, TofEcho)>,
    /// Uploaded echoes whose write is still in flight, by upload id: the fix does not use
    /// them (a cycle that closes first goes without them).
    pub pending: Vec<(u64, f64, TofEcho)>,
    /// Converted ranges (Unix time).
    pub ranges: Vec<(f64, RangeMeasurement)>,
    /// Keys ([`echo_key`]) of the uploaded echoes in `echoes`: one already there is a
    /// duplicate (a retried batch), found without scanning the cycle.
    pub stored_keys: HashSet<EchoKey>,
    /// Woken when every expected anchor answered.
    pub done: Arc<Notify>,
    /// Anchors whose echoes for this device were stamped outside the cycle's window (more
    /// than [`JOIN_SLACK_S`] outside its span), with the smallest and largest offset from the
    /// span, s (negative: before its start): their clocks are off the server's, and a fix
    /// that lacks them says so.
    pub outside: HashMap<String, (f64, f64)>,
}

/// An echo's identity: anchor, and the bits of its time, rate and cycles.
pub type EchoKey = (String, u64, u64, u64);

/// Uploaded echoes that the store already held under another cycle (or none): old
/// measurements retried, by device and [`EchoKey`]. [`Cycles::confirm`] leaves them out of
/// the cycle they landed in.
pub type Retried = HashSet<(String, EchoKey)>;

/// The [`Retried`] entry of an echo of `device` at Unix time `t`.
pub fn retried_key(device: &str, t: f64, e: &TofEcho) -> (String, EchoKey) {
    (device.to_string(), echo_key(t, e))
}

/// The key of an echo at Unix time `t`.
fn echo_key(t: f64, e: &TofEcho) -> EchoKey {
    (
        e.anchor.clone(),
        t.to_bits(),
        e.rate_mbps.to_bits(),
        e.cycles.to_bits(),
    )
}

impl OpenCycle {
    /// The core's window for this cycle (times in Unix s).
    pub fn window(&self) -> CycleWindow {
        let mut times: Vec<f64> = self.echoes.iter().map(|e| e.0).collect();
        times.extend(self.ranges.iter().map(|r| r.0));
        CycleWindow {
            k: 0,
            start_s: self.t_start,
            end_s: self.t_end,
            echoes: self.echoes.iter().map(|e| e.1.clone()).collect(),
            ranges: self.ranges.iter().map(|r| r.1.clone()).collect(),
            times_s: times,
        }
    }
}

#[derive(Debug, Default)]
struct AnchorSlot {
    last_poll: f64,
    queue: VecDeque<RangingRequest>,
    notify: Arc<Notify>,
}

/// All open cycles and the anchors' request queues.
#[derive(Debug, Default)]
pub struct Cycles {
    next_id: Mutex<u64>,
    next_upload: std::sync::atomic::AtomicU64,
    open: Mutex<HashMap<String, OpenCycle>>,
    anchors: Mutex<HashMap<String, AnchorSlot>>,
}

/// Uploaded echoes that joined open cycles and wait for their write
/// ([`Cycles::add_uploaded`]).
#[derive(Debug)]
pub struct Upload {
    id: u64,
    /// (device, cycle id) of every cycle the upload joined.
    cycles: HashSet<(String, u64)>,
}

/// What became of one uploaded echo ([`Cycles::add_uploaded`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Joined {
    /// It joined the open cycle of this id.
    Cycle(u64),
    /// No cycle of its device is open.
    No,
    /// Its device's cycle is open, but the echo is stamped more than [`JOIN_SLACK_S`] outside
    /// the cycle's span [`start_s`, `end_s`] (Unix s, the server's clock), by `by_s` s from the
    /// span (negative: before its start). Measured in that cycle, its anchor's clock is at
    /// least `|by_s|` off the server's.
    Outside {
        /// The cycle's start, Unix s.
        start_s: f64,
        /// The cycle's end, Unix s.
        end_s: f64,
        /// Signed distance of the echo's time from the span, s.
        by_s: f64,
    },
    /// The open cycle already holds the same echo stored (anchor, time, rate and cycles
    /// alike): a batch sent again, not a new measurement. It is skipped.
    Duplicate,
}

/// A cycle for this device is already open.
#[derive(Debug)]
pub struct AlreadyOpen;

impl Cycles {
    /// Cycle ids continue after `last_id`.
    pub fn new(last_id: u64) -> Self {
        Self {
            next_id: Mutex::new(last_id),
            ..Default::default()
        }
    }

    /// Opens a cycle for `device`; returns (id, deadline, done, anchors asked).
    pub fn open(
        &self,
        device: &str,
        now: f64,
        cycle_s: f64,
    ) -> Result<(u64, f64, Arc<Notify>, usize), AlreadyOpen> {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        if open.contains_key(device) {
            return Err(AlreadyOpen);
        }
        let id = {
            let mut n = self.next_id.lock().unwrap_or_else(|e| e.into_inner());
            *n += 1;
            *n
        };
        let t_end = now + cycle_s;
        let mut expected = HashSet::new();
        {
            let mut anchors = self.anchors.lock().unwrap_or_else(|e| e.into_inner());
            for (a, slot) in anchors.iter_mut() {
                if now - slot.last_poll <= ANCHOR_ACTIVE_S {
                    expected.insert(a.clone());
                    slot.queue.push_back(RangingRequest {
                        cycle: id,
                        device: device.to_string(),
                        t_start: now,
                        t_end,
                    });
                    slot.notify.notify_one();
                }
            }
        }
        let done = Arc::new(Notify::new());
        let n = expected.len();
        open.insert(
            device.to_string(),
            OpenCycle {
                id,
                t_start: now,
                t_end,
                expected,
                answered: HashSet::new(),
                echoes: Vec::new(),
                pending: Vec::new(),
                ranges: Vec::new(),
                stored_keys: HashSet::new(),
                done: done.clone(),
                outside: HashMap::new(),
            },
        );
        Ok((id, t_end, done, n))
    }

    /// Adds virtual-testbed measurements to `device`'s open cycle.
    pub fn add_virtual(
        &self,
        device: &str,
        echoes: Vec<(f64, TofEcho)>,
        ranges: Vec<(f64, RangeMeasurement)>,
    ) {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(c) = open.get_mut(device) {
            c.echoes.extend(echoes);
            c.ranges.extend(ranges);
        }
    }

    /// Adds uploaded echoes to the open cycles of their devices, as pending; returns the
    /// upload (its id and the cycles it joined) and what became of each echo ([`Joined`]:
    /// the cycle it joined, none, or a duplicate of one the cycle already holds, which is
    /// not added). Once the echoes are stored, [`Cycles::confirm`] hands them to the fix and
    /// counts the anchor as answered; if they could not be, [`Cycles::withdraw`] drops them.
    /// An upload that is neither (its request went away) is never used.
    pub fn add_uploaded(&self, echoes: &[(String, f64, TofEcho)]) -> (Upload, Vec<Joined>) {
        let id = 1 + self
            .next_upload
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mut cycles = HashSet::new();
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        let joined = echoes
            .iter()
            .map(|(dev, t, e)| match open.get_mut(dev) {
                Some(c) if (c.t_start - JOIN_SLACK_S..=c.t_end + JOIN_SLACK_S).contains(t) => {
                    // Only stored echoes count: a pending one may belong to a request that
                    // went away and will never be confirmed, and its retry must be used.
                    // Two uploads in flight at once are deduplicated when they settle.
                    if c.stored_keys.contains(&echo_key(*t, e)) {
                        return Joined::Duplicate;
                    }
                    c.pending.push((id, *t, e.clone()));
                    cycles.insert((dev.clone(), c.id));
                    Joined::Cycle(c.id)
                }
                Some(c) => {
                    let by_s = if *t < c.t_start {
                        t - c.t_start
                    } else {
                        t - c.t_end
                    };
                    let span = c.outside.entry(e.anchor.clone()).or_insert((by_s, by_s));
                    *span = (span.0.min(by_s), span.1.max(by_s));
                    Joined::Outside {
                        start_s: c.t_start,
                        end_s: c.t_end,
                        by_s,
                    }
                }
                None => Joined::No,
            })
            .collect();
        (Upload { id, cycles }, joined)
    }

    /// `upload` of `anchor` is stored: its echoes join the cycles still open that they were
    /// added to, but for those in `retried` (the store already held them under another cycle:
    /// an old echo sent again, stamped near enough to this cycle to land in it); the anchor
    /// answered each cycle that one of its other echoes joined, and a cycle every asked
    /// anchor answered is woken to close.
    pub fn confirm(&self, anchor: &str, upload: &Upload, retried: &Retried) {
        self.settle(upload, Some((anchor, retried)));
    }

    /// `upload` could not be stored: its pending echoes are dropped.
    pub fn withdraw(&self, upload: &Upload) {
        self.settle(upload, None);
    }

    fn settle(&self, upload: &Upload, stored: Option<(&str, &Retried)>) {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        for (dev, id) in &upload.cycles {
            let Some(c) = open.get_mut(dev).filter(|c| c.id == *id) else {
                continue;
            };
            let (mine, rest): (Vec<_>, Vec<_>) =
                c.pending.drain(..).partition(|(u, ..)| *u == upload.id);
            c.pending = rest;
            let Some((anchor, retried)) = stored else {
                continue;
            };
            let mut answered = false;
            for (_, t, e) in mine {
                let key = echo_key(t, &e);
                if retried.contains(&(dev.clone(), key.clone())) {
                    continue;
                }
                answered = true;
                if c.stored_keys.insert(key) {
                    c.echoes.push((t, e));
                }
            }
            if answered
                && c.expected.contains(anchor)
                && c.answered.insert(anchor.to_string())
                && c.answered.len() >= c.expected.len()
            {
                c.done.notify_one();
            }
        }
    }

    /// Closes `device`'s cycle and hands it over.
    pub fn close(&self, device: &str) -> Option<OpenCycle> {
        self.open
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(device)
    }

    /// Drops `device`'s cycle if it is still cycle `id` (a request that went away).
    pub fn abandon(&self, device: &str, id: u64) {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        if open.get(device).is_some_and(|c| c.id == id) {
            open.remove(device);
        }
    }

    /// An anchor polls: its queued requests (drained) and the notifier to wait on.
    pub fn poll(&self, anchor: &str, now: f64) -> (Vec<RangingRequest>, Arc<Notify>) {
        let mut anchors = self.anchors.lock().unwrap_or_else(|e| e.into_inner());
        let slot = anchors.entry(anchor.to_string()).or_default();
        slot.last_poll = now;
        // Requests whose cycle is over are useless to the anchor.
        let reqs: Vec<_> = slot.queue.drain(..).filter(|r| r.t_end >= now).collect();
        (reqs, slot.notify.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycle_closes_when_every_polling_anchor_answered() {
        let c = Cycles::new(0);
        c.poll("A1", 100.0);
        c.poll("A2", 100.0);
        let (id, t_end, _done, n) = c.open("d", 100.5, 0.8).unwrap();
        assert_eq!((id, n), (1, 2));
        assert!((t_end - 101.3).abs() < 1e-9);
        assert!(c.open("d", 100.6, 0.8).is_err());
        let (reqs, _) = c.poll("A1", 100.6);
        assert_eq!(reqs.len(), 1);
        assert_eq!(reqs[0].device, "d");
        let e = TofEcho {
            anchor: "A1".into(),
            rate_mbps: 11.0,
            cycles: 19050.0,
        };
        let e2 = TofEcho {
            anchor: "A2".into(),
            ..e.clone()
        };
        let up = [("d".into(), 100.7, e.clone()), ("x".into(), 1.0, e)];
        let (u, j) = c.add_uploaded(&up);
        assert_eq!(j, vec![Joined::Cycle(1), Joined::No]);
        c.confirm("A1", &u, &Retried::new());
        // Echoes stamped outside the cycle's span (another cycle's, or a wrong clock) do
        // not join it, and do not count as an answer.
        let up = [
            ("d".into(), 1e9, e2.clone()),
            ("d".into(), 100.5 - JOIN_SLACK_S - 0.01, e2.clone()),
            ("d".into(), 101.3 + JOIN_SLACK_S + 0.01, e2),
        ];
        let (u, stale) = c.add_uploaded(&up);
        let by = |j: Joined| match j {
            Joined::Outside {
                start_s,
                end_s,
                by_s,
            } => {
                assert_eq!((start_s, end_s), (100.5, t_end));
                by_s
            }
            other => panic!("{other:?}: not outside"),
        };
        let near = |a: f64, b: f64| (a - b).abs() < 1e-6;
        assert!(near(by(stale[0]), 1e9 - t_end));
        assert!(near(by(stale[1]), -JOIN_SLACK_S - 0.01));
        assert!(near(by(stale[2]), JOIN_SLACK_S + 0.01));
        c.confirm("A2", &u, &Retried::new());
        let cy = c.close("d").unwrap();
        assert_eq!(cy.answered.len(), 1);
        // A2 is named as the anchor whose echoes missed the window, with their offsets.
        let (lo, hi) = cy.outside["A2"];
        assert!(near(lo, -JOIN_SLACK_S - 0.01) && near(hi, 1e9 - t_end));
        assert!(!cy.outside.contains_key("A1"));
        assert_eq!(cy.window().len(), 1);
        assert!(c.close("d").is_none());
    }

    #[test]
    fn only_stored_uploads_reach_the_fix_and_answer_it() {
        let c = Cycles::new(0);
        c.poll("A1", 100.0);
        c.poll("A2", 100.0);
        let (id, ..) = c.open("d", 100.5, 0.8).unwrap();
        let echo = |a: &str, cycles: f64| TofEcho {
            anchor: a.into(),
            rate_mbps: 11.0,
            cycles,
        };
        let kept = [("d".to_string(), 100.6, echo("A2", 19050.0))];
        let (u_kept, j) = c.add_uploaded(&kept);
        assert_eq!(j, vec![Joined::Cycle(id)]);
        c.confirm("A2", &u_kept, &Retried::new());
        // Two uploads of A1 in flight at once: one refused, one still being written when
        // the cycle closes. Neither reaches the fix, nor answers for A1.
        let failed = [
            ("d".to_string(), 100.7, echo("A1", 19050.0)),
            ("d".to_string(), 100.71, echo("A1", 19050.0)),
        ];
        let (u_failed, joined) = c.add_uploaded(&failed);
        assert_eq!(joined, vec![Joined::Cycle(id), Joined::Cycle(id)]);
        let in_flight = [("d".to_string(), 100.72, echo("A1", 19050.0))];
        let (u_flight, _) = c.add_uploaded(&in_flight);
        c.withdraw(&u_failed);
        let cy = c.close("d").unwrap();
        assert_eq!(cy.echoes, vec![(100.6, echo("A2", 19050.0))]);
        assert_eq!(cy.pending.len(), 1);
        assert_eq!(cy.window().len(), 1);
        assert_eq!(cy.answered, HashSet::from(["A2".to_string()]));
        // Its write ends after the close, and another cycle of the device is left alone.
        let (id2, ..) = c.open("d", 102.0, 0.8).unwrap();
        c.confirm("A1", &u_flight, &Retried::new());
        let cy = c.close("d").unwrap();
        assert_eq!((cy.id, cy.echoes.len(), cy.answered.len()), (id2, 0, 0));
    }

    /// An echo the open cycle already holds stored is a repeat: a retried batch adds nothing.
    /// A pending one is not (its request may have gone away), and twin uploads in flight
    /// keep one copy when they settle.
    #[test]
    fn an_echo_the_cycle_holds_is_a_duplicate() {
        let c = Cycles::new(0);
        c.poll("A1", 100.0);
        let (id, ..) = c.open("d", 100.5, 0.8).unwrap();
        let e = TofEcho {
            anchor: "A1".into(),
            rate_mbps: 11.0,
            cycles: 19050.0,
        };
        let one = [("d".to_string(), 100.6, e.clone())];
        // The first upload's request goes away before it settles: its retry is used.
        let (_gone, j) = c.add_uploaded(&one);
        assert_eq!(j, vec![Joined::Cycle(id)]);
        let (retry, j) = c.add_uploaded(&one);
        assert_eq!(j, vec![Joined::Cycle(id)], "a pending echo is no duplicate");
        // Another copy in flight at the same time, confirmed after it: kept once.
        let (twin, _) = c.add_uploaded(&one);
        c.confirm("A1", &retry, &Retried::new());
        c.confirm("A1", &twin, &Retried::new());
        // Once stored, the same echo again is a duplicate; a different one is not.
        let other = [(
            "d".to_string(),
            100.6,
            TofEcho {
                cycles: 19051.0,
                ..e
            },
        )];
        let (_, j) = c.add_uploaded(&[one[0].clone(), other[0].clone()]);
        assert_eq!(j, vec![Joined::Duplicate, Joined::Cycle(id)], "stored");
        assert_eq!(c.close("d").unwrap().echoes.len(), 1);
    }

    /// An echo the store held under an earlier cycle, retried and stamped within
    /// [`JOIN_SLACK_S`] of the next one, is left out of it and does not answer it for its
    /// anchor; the anchor's own echoes in the same upload still do.
    #[test]
    fn a_retried_old_echo_neither_joins_nor_answers_the_cycle_it_lands_in() {
        let c = Cycles::new(0);
        c.poll("A1", 100.0);
        let (id, ..) = c.open("d", 100.5, 0.8).unwrap();
        let echo = |cycles: f64| TofEcho {
            anchor: "A1".into(),
            rate_mbps: 11.0,
            cycles,
        };
        // Stamped in the previous cycle, 0.4 s before this one's start.
        let old = ("d".to_string(), 100.1, echo(19050.0));
        let (u, j) = c.add_uploaded(std::slice::from_ref(&old));
        assert_eq!(j, vec![Joined::Cycle(id)], "it lands in the window");
        let retried = Retried::from([retried_key(&old.0, old.1, &old.2)]);
        c.confirm("A1", &u, &retried);
        {
            let open = c.open.lock().unwrap();
            let cy = &open["d"];
            assert!(cy.answered.is_empty() && cy.echoes.is_empty() && cy.pending.is_empty());
        }
        // With a new echo of this cycle in the same upload, only that one joins and answers.
        let new = ("d".to_string(), 100.6, echo(19051.0));
        let (u, _) = c.add_uploaded(&[old, new.clone()]);
        c.confirm("A1", &u, &retried);
        let cy = c.close("d").unwrap();
        assert_eq!(cy.echoes, vec![(new.1, new.2)]);
        assert_eq!(cy.answered, HashSet::from(["A1".to_string()]));
    }
}
