//! Taps: where a recorder (the LeRobot recorder, a logger) subscribes to what the runtime
//! sees without ever slowing it. The control loop publishes robot states and the commands
//! it sends ([`ControlTapEvent`]); the camera thread publishes every frame it accepts. Each
//! subscriber has its own bounded channel: the publisher only `try_send`s, a subscriber
//! that falls behind loses values (counted, per subscriber), and nobody else notices.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};

use srt_core::backend::{RobotCommand, RobotState};
use srt_core::time::Timestamp;

use crate::bus::{lock, try_lock};

/// What the control loop publishes.
// Unboxed: boxing the state would allocate in every tick.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum ControlTapEvent {
    /// A state the backend returned, read at `at`.
    State {
        /// The tick's time.
        at: Timestamp,
        /// The state.
        state: RobotState,
    },
    /// A command the loop sent at `at`.
    Command {
        /// The tick's time.
        at: Timestamp,
        /// The command.
        command: RobotCommand,
        /// Whether the backend took it.
        accepted: bool,
    },
}

struct Subscriber<T> {
    sender: SyncSender<T>,
    dropped: Arc<AtomicU64>,
}

/// A publisher any number of subscribers listen to, each at its own pace.
pub struct Tap<T> {
    subscribers: Mutex<Vec<Subscriber<T>>>,
    /// Values not offered to anyone because a subscriber was being added at that moment.
    missed: AtomicU64,
}

impl<T> Default for Tap<T> {
    fn default() -> Self {
        Tap {
            subscribers: Mutex::new(Vec::with_capacity(8)),
            missed: AtomicU64::new(0),
        }
    }
}

impl<T> std::fmt::Debug for Tap<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tap")
            .field("subscribers", &lock(&self.subscribers).len())
            .finish_non_exhaustive()
    }
}

/// One subscriber's end.
#[derive(Debug)]
pub struct Subscription<T> {
    /// Values, in the order they were published. Private: read through the methods below,
    /// which never park on the channel (a parked receiver would make the publisher's
    /// `try_send` take the channel's lock; see [`crate::bus::poll_recv`]).
    receiver: Receiver<T>,
    dropped: Arc<AtomicU64>,
}

impl<T> Subscription<T> {
    /// The next value, if one is waiting.
    pub fn try_recv(&self) -> Option<T> {
        self.receiver.try_recv().ok()
    }

    /// Every value waiting now, in order.
    pub fn try_iter(&self) -> impl Iterator<Item = T> + '_ {
        self.receiver.try_iter()
    }

    /// The next value within `timeout` (polled every 2 ms), or `None`; also `None` once
    /// the publisher is gone and nothing is left.
    pub fn recv_timeout(&self, timeout: std::time::Duration) -> Option<T> {
        crate::bus::poll_recv(&self.receiver, timeout).ok()
    }

    /// Values this subscriber lost because its channel was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

impl<T: Clone> Tap<T> {
    /// A tap with no subscriber.
    pub fn new() -> Tap<T> {
        Tap::default()
    }

    /// A new subscriber with room for `capacity` values (at least 1).
    pub fn subscribe(&self, capacity: usize) -> Subscription<T> {
        let (sender, receiver) = mpsc::sync_channel(capacity.max(1));
        let dropped = Arc::new(AtomicU64::new(0));
        lock(&self.subscribers).push(Subscriber {
            sender,
            dropped: Arc::clone(&dropped),
        });
        Subscription { receiver, dropped }
    }

    /// Subscribers listening.
    pub fn subscribers(&self) -> usize {
        lock(&self.subscribers).len()
    }

    /// Whether anyone listens (a cheap check before building a value to publish).
    pub fn is_listened(&self) -> bool {
        try_lock(&self.subscribers).is_none_or(|s| !s.is_empty())
    }

    /// Values missed by every subscriber because one was being added as they came.
    pub fn missed(&self) -> u64 {
        self.missed.load(Ordering::Relaxed)
    }

    /// Offers `value` to every subscriber without waiting: a full channel counts a drop for
    /// its subscriber, a subscriber gone is forgotten. Allocates nothing itself (the clone
    /// is the value's own).
    pub fn publish(&self, value: &T) {
        let Some(mut subscribers) = try_lock(&self.subscribers) else {
            // `subscribe` holds the lock for a push: never wait for it.
            self.missed.fetch_add(1, Ordering::Relaxed);
            return;
        };
        subscribers.retain(|s| match s.sender.try_send(value.clone()) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) => {
                s.dropped.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(TrySendError::Disconnected(_)) => false,
        });
    }
}
