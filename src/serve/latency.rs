//! The put-to-frame latency of wall parameters, as the serving process sees it: from the
//! arrival of a parameter put (its Zenoh sample) to the end of the publication of the
//! first frame computed with its value (`docs/zenoh.md`, "Stats"). It leaves out the
//! network and the controller, so a controller can tell its own share from the server's.

use crate::study::table::median;
use serde::Serialize;
use std::collections::VecDeque;
use std::time::Instant;

/// How many of the latest latencies the median is taken over.
const WINDOW: usize = 256;

/// The accepted puts not yet shown in a frame, and the latencies of those that were.
#[derive(Debug, Default)]
pub struct PutLatency {
    /// `(parameter, value, arrival)`: at most one per parameter (a later put replaces it,
    /// as its value replaces the earlier one at the step boundary).
    waiting: Vec<(String, f64, Instant)>,
    /// The latest latencies in seconds, oldest first.
    recent: VecDeque<f64>,
    /// The median of `recent`, updated when a latency is added (not at every frame).
    median: Option<f64>,
    count: usize,
    max: f64,
}

/// The figures of [`PutLatency`] in the stats and the end-of-run summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PutLatencySummary {
    /// Puts shown in a frame so far.
    pub count: usize,
    /// Puts accepted and not yet shown.
    pub waiting: usize,
    /// Seconds: the last put shown, the median of the latest 256 and the largest so far
    /// (`null` before the first).
    pub last_seconds: Option<f64>,
    pub median_seconds: Option<f64>,
    pub max_seconds: Option<f64>,
}

impl PutLatency {
    /// An accepted put of `value` on `name` that arrived at `received`.
    pub fn wait_for(&mut self, name: String, value: f64, received: Instant) {
        self.waiting.retain(|(n, _, _)| *n != name);
        self.waiting.push((name, value, received));
    }

    /// A frame computed with `params` was published at `now`: the puts it shows end.
    pub fn frame_published(&mut self, params: &[(String, f64)], now: Instant) {
        let mut shown = Vec::new();
        self.waiting.retain(|(name, value, received)| {
            let is_shown = params.iter().any(|(n, v)| n == name && v == value);
            if is_shown {
                shown.push(now.saturating_duration_since(*received).as_secs_f64());
            }
            !is_shown
        });
        if shown.is_empty() {
            return;
        }
        for s in shown {
            if self.recent.len() == WINDOW {
                self.recent.pop_front();
            }
            self.recent.push_back(s);
            self.count += 1;
            self.max = self.max.max(s);
        }
        self.median = Some(median(self.recent.make_contiguous()));
    }

    pub fn summary(&self) -> PutLatencySummary {
        PutLatencySummary {
            count: self.count,
            waiting: self.waiting.len(),
            last_seconds: self.recent.back().copied(),
            median_seconds: self.median,
            max_seconds: (self.count > 0).then_some(self.max),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn params(v: f64) -> Vec<(String, f64)> {
        vec![("radius".to_string(), v)]
    }

    #[test]
    fn a_put_ends_at_the_first_frame_with_its_value() {
        let t0 = Instant::now();
        let mut l = PutLatency::default();
        l.wait_for("radius".into(), 0.402, t0);
        // A frame on the way there (a limited step) does not show it.
        l.frame_published(&params(0.401), t0 + Duration::from_millis(3));
        assert_eq!(l.summary().count, 0);
        assert_eq!(l.summary().waiting, 1);
        l.frame_published(&params(0.402), t0 + Duration::from_millis(7));
        let s = l.summary();
        assert_eq!((s.count, s.waiting), (1, 0));
        assert!((s.last_seconds.unwrap() - 0.007).abs() < 1e-9);
        // Later frames with the same value count it once.
        l.frame_published(&params(0.402), t0 + Duration::from_millis(9));
        assert_eq!(l.summary().count, 1);
    }

    #[test]
    fn a_later_put_replaces_the_earlier_and_the_median_is_over_the_shown() {
        let t0 = Instant::now();
        let mut l = PutLatency::default();
        l.wait_for("radius".into(), 0.41, t0);
        l.wait_for("radius".into(), 0.42, t0 + Duration::from_millis(1));
        l.frame_published(&params(0.41), t0 + Duration::from_millis(2));
        assert_eq!(l.summary().count, 0, "the replaced put must not end");
        l.frame_published(&params(0.42), t0 + Duration::from_millis(5));
        l.wait_for("radius".into(), 0.43, t0 + Duration::from_millis(5));
        l.frame_published(&params(0.43), t0 + Duration::from_millis(25));
        let s = l.summary();
        assert_eq!(s.count, 2);
        assert!((s.median_seconds.unwrap() - 0.012).abs() < 1e-9);
        assert!((s.max_seconds.unwrap() - 0.020).abs() < 1e-9);
    }
}
