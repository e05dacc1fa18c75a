//! Time as the control loop sees it: monotonic timestamps from an injected clock.
//!
//! Every rule that depends on time (deadman heartbeat, frame and chunk freshness, backend
//! liveness, interpolation) reads a [`Timestamp`] handed to it, never the wall clock, so tests
//! can drive time exactly with a [`ManualClock`].

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

/// A point in monotonic time, in nanoseconds since the clock's origin.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
pub struct Timestamp {
    nanos: u64,
}

impl Timestamp {
    /// The clock's origin.
    pub const ZERO: Self = Self { nanos: 0 };

    /// A timestamp `nanos` nanoseconds after the origin.
    pub const fn from_nanos(nanos: u64) -> Self {
        Self { nanos }
    }

    /// A timestamp `time_s` seconds after the origin. Negative or non-finite input saturates
    /// to the origin (or to the far future for +inf), because a clock never reads negative.
    pub fn from_secs_f64(time_s: f64) -> Self {
        if time_s.is_nan() || time_s <= 0.0 {
            return Self::ZERO;
        }
        let nanos = time_s * 1e9;
        if nanos >= u64::MAX as f64 {
            Self { nanos: u64::MAX }
        } else {
            Self {
                nanos: nanos.round() as u64,
            }
        }
    }

    /// Nanoseconds since the origin.
    pub const fn as_nanos(self) -> u64 {
        self.nanos
    }

    /// Seconds since the origin.
    pub fn as_secs_f64(self) -> f64 {
        self.nanos as f64 * 1e-9
    }

    /// `self - earlier` in seconds; negative when `earlier` is in fact later.
    pub fn seconds_since(self, earlier: Timestamp) -> f64 {
        if self.nanos >= earlier.nanos {
            (self.nanos - earlier.nanos) as f64 * 1e-9
        } else {
            -((earlier.nanos - self.nanos) as f64 * 1e-9)
        }
    }

    /// This timestamp moved `duration_s` seconds later (earlier for a negative value),
    /// saturating at the origin and at the far future.
    pub fn add_secs_f64(self, duration_s: f64) -> Timestamp {
        let delta_nanos = (duration_s * 1e9).round();
        if delta_nanos >= 0.0 {
            Timestamp {
                nanos: self
                    .nanos
                    .saturating_add(delta_nanos.min(u64::MAX as f64) as u64),
            }
        } else {
            Timestamp {
                nanos: self
                    .nanos
                    .saturating_sub((-delta_nanos).min(u64::MAX as f64) as u64),
            }
        }
    }
}

/// A source of monotonic time. The control loop, the safety gate and chunk execution take
/// their time from one of these, so a test can substitute a [`ManualClock`].
pub trait Clock: Send + Sync {
    /// The current time.
    fn now(&self) -> Timestamp;
}

/// The process's monotonic clock, with its origin at construction.
#[derive(Debug, Clone)]
pub struct MonotonicClock {
    origin: std::time::Instant,
}

impl MonotonicClock {
    /// A clock whose origin is now.
    pub fn new() -> Self {
        Self {
            origin: std::time::Instant::now(),
        }
    }
}

impl Default for MonotonicClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> Timestamp {
        let nanos = self.origin.elapsed().as_nanos();
        Timestamp::from_nanos(u64::try_from(nanos).unwrap_or(u64::MAX))
    }
}

/// A clock that only moves when told to. Clones share the same time, so a test can hand one
/// clone to the system under test and advance another.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    nanos: Arc<AtomicU64>,
}

impl ManualClock {
    /// A clock reading `start`.
    pub fn new(start: Timestamp) -> Self {
        Self {
            nanos: Arc::new(AtomicU64::new(start.as_nanos())),
        }
    }

    /// Moves the clock forward by `duration_s` seconds (a negative value is ignored: monotonic
    /// time never runs backwards).
    pub fn advance_s(&self, duration_s: f64) {
        if duration_s > 0.0 {
            let delta = Timestamp::ZERO.add_secs_f64(duration_s).as_nanos();
            self.nanos.fetch_add(delta, Ordering::SeqCst);
        }
    }

    /// Sets the clock to `time`, if that is not earlier than the current reading.
    pub fn set(&self, time: Timestamp) {
        self.nanos.fetch_max(time.as_nanos(), Ordering::SeqCst);
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Timestamp {
        Timestamp::from_nanos(self.nanos.load(Ordering::SeqCst))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_round_trip_and_signed_differences() {
        let a = Timestamp::from_secs_f64(1.25);
        let b = Timestamp::from_secs_f64(1.0);
        assert_eq!(a.as_nanos(), 1_250_000_000);
        assert!((a.seconds_since(b) - 0.25).abs() < 1e-12);
        assert!((b.seconds_since(a) + 0.25).abs() < 1e-12);
        assert_eq!(b.add_secs_f64(0.25), a);
        assert_eq!(a.add_secs_f64(-0.25), b);
        assert_eq!(b.add_secs_f64(-5.0), Timestamp::ZERO);
        assert_eq!(Timestamp::from_secs_f64(f64::NAN), Timestamp::ZERO);
        assert_eq!(Timestamp::from_secs_f64(-1.0), Timestamp::ZERO);
    }

    #[test]
    fn manual_clock_is_shared_and_monotonic() {
        let clock = ManualClock::new(Timestamp::from_secs_f64(2.0));
        let view = clock.clone();
        clock.advance_s(0.5);
        assert_eq!(view.now(), Timestamp::from_secs_f64(2.5));
        clock.advance_s(-1.0);
        clock.set(Timestamp::from_secs_f64(1.0));
        assert_eq!(view.now(), Timestamp::from_secs_f64(2.5));
        clock.set(Timestamp::from_secs_f64(3.0));
        assert_eq!(view.now(), Timestamp::from_secs_f64(3.0));
    }

    #[test]
    fn monotonic_clock_never_goes_back() {
        let clock = MonotonicClock::new();
        let a = clock.now();
        let b = clock.now();
        assert!(b >= a);
    }
}
