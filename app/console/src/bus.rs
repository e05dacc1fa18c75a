//! How the console's threads talk: latest-value slots (a newer value replaces an unread
//! older one, so a slow reader never backs a writer up) and the per-camera frame times the
//! control loop checks. Every lock here is held only to move or clone a value.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;

use srt_core::camera::CameraId;
use srt_core::time::Timestamp;

/// Locks `mutex`, ignoring poisoning: every value behind these locks is replaced whole, so a
/// panic elsewhere cannot leave one half-written.
pub fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A named thread that runs until asked to stop: its stop flag and its handle. Stopping (or
/// dropping) sets the flag and waits for it; every long-lived console thread is one.
#[derive(Debug)]
pub struct StoppableThread {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl StoppableThread {
    /// Starts `body` on a thread called `name`; `body` polls the flag it is given.
    pub fn spawn(
        name: &str,
        body: impl FnOnce(&AtomicBool) + Send + 'static,
    ) -> std::io::Result<StoppableThread> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || body(&flag))?;
        Ok(StoppableThread {
            stop,
            thread: Some(thread),
        })
    }

    /// Whether the thread has not been stopped yet.
    pub fn is_running(&self) -> bool {
        self.thread.is_some()
    }

    /// Whether the thread ended without being asked to.
    pub fn ended_on_its_own(&self) -> bool {
        self.thread.as_ref().is_some_and(JoinHandle::is_finished)
            && !self.stop.load(Ordering::Relaxed)
    }

    /// Asks the thread to stop and waits for it.
    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            // A thread that panicked has already stopped; there is nothing more to do.
            let _ = thread.join();
        }
    }
}

impl Drop for StoppableThread {
    fn drop(&mut self) {
        self.stop();
    }
}

/// A one-value mailbox: `put` replaces whatever is unread.
#[derive(Debug)]
pub struct Latest<T> {
    slot: Mutex<Option<T>>,
    /// Values ever put; lets a reader see that something new arrived without taking it.
    version: AtomicU64,
    /// Values replaced before anyone read them.
    overwritten: AtomicU64,
}

impl<T> Default for Latest<T> {
    fn default() -> Self {
        Latest {
            slot: Mutex::new(None),
            version: AtomicU64::new(0),
            overwritten: AtomicU64::new(0),
        }
    }
}

impl<T> Latest<T> {
    /// An empty mailbox.
    pub fn new() -> Self {
        Self::default()
    }

    /// Puts `value`, replacing an unread one.
    pub fn put(&self, value: T) {
        if lock(&self.slot).replace(value).is_some() {
            self.overwritten.fetch_add(1, Ordering::Relaxed);
        }
        self.version.fetch_add(1, Ordering::Release);
    }

    /// Takes the unread value, if any.
    pub fn take(&self) -> Option<T> {
        lock(&self.slot).take()
    }

    /// How many values were ever put.
    pub fn version(&self) -> u64 {
        self.version.load(Ordering::Acquire)
    }

    /// How many values were replaced unread.
    pub fn overwritten(&self) -> u64 {
        self.overwritten.load(Ordering::Relaxed)
    }
}

impl<T: Clone> Latest<T> {
    /// A copy of the unread value, leaving it in place.
    pub fn peek(&self) -> Option<T> {
        lock(&self.slot).clone()
    }
}

/// The newest capture time of each camera, written by the camera thread and read by the
/// control loop every tick without a lock.
#[derive(Debug, Default)]
pub struct CameraTimes {
    /// Nanoseconds on the console clock, plus one (0 means no frame yet), in
    /// [`CameraId::ALL`] order.
    nanos_plus_one: [AtomicU64; 4],
}

impl CameraTimes {
    /// Records a frame of `camera` captured at `at`.
    pub fn record(&self, camera: CameraId, at: Timestamp) {
        self.nanos_plus_one[index_of(camera)].store(at.as_nanos() + 1, Ordering::Release);
    }

    /// The newest capture time of `camera`.
    pub fn get(&self, camera: CameraId) -> Option<Timestamp> {
        match self.nanos_plus_one[index_of(camera)].load(Ordering::Acquire) {
            0 => None,
            n => Some(Timestamp::from_nanos(n - 1)),
        }
    }

    /// Every camera that has delivered, with its newest capture time.
    pub fn all(&self) -> Vec<(CameraId, Timestamp)> {
        CameraId::ALL
            .into_iter()
            .filter_map(|c| self.get(c).map(|t| (c, t)))
            .collect()
    }
}

/// The `q` quantile (0 to 1, nearest rank) of `values`; 0 when there are none.
pub fn quantile(values: impl IntoIterator<Item = f64>, q: f64) -> f64 {
    let mut sorted: Vec<f64> = values.into_iter().collect();
    if sorted.is_empty() {
        return 0.0;
    }
    sorted.sort_by(f64::total_cmp);
    let i = ((sorted.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// A camera's position in [`CameraId::ALL`].
pub fn index_of(camera: CameraId) -> usize {
    CameraId::ALL.iter().position(|c| *c == camera).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latest_keeps_only_the_newest_and_counts_what_it_dropped() {
        let slot = Latest::new();
        slot.put(1);
        slot.put(2);
        assert_eq!(slot.peek(), Some(2));
        assert_eq!(slot.take(), Some(2));
        assert_eq!(slot.take(), None);
        assert_eq!(slot.version(), 2);
        assert_eq!(slot.overwritten(), 1);
    }

    #[test]
    #[allow(clippy::float_cmp)] // exact picks from the input
    fn quantiles_take_the_nearest_rank() {
        assert_eq!(quantile([], 0.5), 0.0);
        assert_eq!(quantile([3.0, 1.0, 2.0], 0.5), 2.0);
        assert_eq!(quantile((1..=100).map(f64::from), 0.99), 99.0);
        assert_eq!(quantile([5.0, 1.0], 1.0), 5.0);
    }

    #[test]
    fn camera_times_distinguish_none_from_time_zero() {
        let times = CameraTimes::default();
        assert_eq!(times.get(CameraId::WristPsm1), None);
        times.record(CameraId::WristPsm1, Timestamp::ZERO);
        assert_eq!(times.get(CameraId::WristPsm1), Some(Timestamp::ZERO));
        assert_eq!(times.all(), vec![(CameraId::WristPsm1, Timestamp::ZERO)]);
    }
}
