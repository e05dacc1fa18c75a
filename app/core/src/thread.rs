//! Named threads that run until asked to stop: the stop-flag-and-join helper every
//! long-lived thread of the console and the simulator is built on.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

/// A named thread that runs until asked to stop: its stop flag and its handle. Stopping (or
/// dropping) sets the flag and waits for it.
#[derive(Debug)]
pub struct StoppableThread {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl StoppableThread {
    /// Starts `body` on a thread called `name`; `body` polls the flag it is given and returns
    /// once it is set.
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

    /// Sets the stop flag without waiting: lets several threads wind down together before
    /// [`StoppableThread::stop`] joins each.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Asks the thread to stop and waits for it. Returns whether it had panicked (`false`
    /// when it was already stopped).
    pub fn stop(&mut self) -> bool {
        self.request_stop();
        // A thread that panicked has already stopped; the caller decides what that means.
        self.thread
            .take()
            .is_some_and(|thread| thread.join().is_err())
    }
}

impl Drop for StoppableThread {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic)]

    use super::*;
    use std::time::Duration;

    #[test]
    fn stop_sets_the_flag_and_joins_a_named_thread() {
        let (name_tx, name_rx) = std::sync::mpsc::sync_channel(1);
        let mut thread = StoppableThread::spawn("srt-test-stoppable", move |stop| {
            name_tx
                .send(std::thread::current().name().map(str::to_owned))
                .unwrap();
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(1));
            }
        })
        .unwrap();
        assert_eq!(
            name_rx.recv().unwrap().as_deref(),
            Some("srt-test-stoppable")
        );
        assert!(thread.is_running());
        assert!(!thread.ended_on_its_own());
        assert!(!thread.stop(), "a clean stop is not a panic");
        assert!(!thread.is_running());
        assert!(!thread.stop(), "a second stop has nothing to join");
    }

    #[test]
    fn a_thread_that_returns_early_ended_on_its_own() {
        let thread = StoppableThread::spawn("srt-test-early", |_| {}).unwrap();
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        while !thread.ended_on_its_own() {
            assert!(std::time::Instant::now() < deadline, "never seen ending");
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(thread.is_running(), "not yet joined");
    }

    #[test]
    fn stop_reports_a_panicked_thread() {
        let mut thread =
            StoppableThread::spawn("srt-test-panics", |_| panic!("deliberate")).unwrap();
        assert!(thread.stop());
    }

    #[test]
    fn dropping_stops_the_thread() {
        let (done_tx, done_rx) = std::sync::mpsc::sync_channel(1);
        let thread = StoppableThread::spawn("srt-test-drop", move |stop| {
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(1));
            }
            done_tx.send(()).unwrap();
        })
        .unwrap();
        drop(thread);
        // The drop joined the thread, so its message is already there.
        assert!(done_rx.try_recv().is_ok());
    }
}
