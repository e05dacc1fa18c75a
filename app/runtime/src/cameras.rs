//! The camera thread `srt-cameras`: polls every camera source, keeps each one's newest frame
//! for the GUI and inference, records capture times for the control loop's freshness check,
//! and measures each feed's frame rate. A camera that stops is reported, not fatal.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use srt_core::camera::{CameraFrame, CameraId, CameraSource, PerCamera};
use srt_core::time::{Clock, Timestamp};

use crate::bus::{CameraTimes, StoppableThread, lock};
use crate::tap::Tap;

/// One feed as the GUI and inference see it.
#[derive(Debug, Clone, Default)]
pub struct FeedState {
    /// The newest frame.
    pub frame: Option<CameraFrame>,
    /// Frames per second over the last second or so.
    pub fps: f64,
    /// Why the camera stopped or its frames were refused, if so.
    pub error: Option<String>,
    /// Frames received.
    pub frames: u64,
    /// Frames refused (bad size).
    pub refused: u64,
}

/// The newest state of every feed.
#[derive(Debug, Default)]
pub struct Feeds {
    feeds: PerCamera<Mutex<FeedState>>,
    /// Every accepted frame, for recorders.
    tap: Tap<CameraFrame>,
}

impl Feeds {
    /// A copy of one feed's state (frames share their pixels).
    pub fn get(&self, camera: CameraId) -> FeedState {
        lock(&self.feeds[camera]).clone()
    }

    /// The newest frame of `camera`.
    pub fn frame(&self, camera: CameraId) -> Option<CameraFrame> {
        lock(&self.feeds[camera]).frame.clone()
    }

    /// Where a recorder subscribes to every accepted frame (never slowing this thread).
    pub fn tap(&self) -> &Tap<CameraFrame> {
        &self.tap
    }

    fn update(&self, camera: CameraId, f: impl FnOnce(&mut FeedState)) {
        f(&mut lock(&self.feeds[camera]));
    }
}

/// The running camera thread (`stop` stops polling and waits for it).
pub type CameraThread = StoppableThread;

/// Polls `sources` every `poll_period` on the thread `srt-cameras`.
pub fn spawn(
    mut sources: Vec<Box<dyn CameraSource>>,
    feeds: Arc<Feeds>,
    times: Arc<CameraTimes>,
    clock: Arc<dyn Clock>,
    poll_period: Duration,
) -> std::io::Result<CameraThread> {
    StoppableThread::spawn("srt-cameras", move |thread_stop| {
        // Arrival times of recent frames per camera, for the rate.
        let mut arrivals: Vec<Vec<Timestamp>> = vec![Vec::new(); sources.len()];
        while !thread_stop.load(Ordering::Relaxed) {
            for (i, source) in sources.iter_mut().enumerate() {
                let camera = source.camera();
                match source.latest() {
                    Ok(Some(frame)) => match frame.validate() {
                        Ok(()) => {
                            let now = clock.now();
                            let recent = &mut arrivals[i];
                            recent.push(now);
                            recent.retain(|t| now.seconds_since(*t) <= 1.0);
                            let fps = if recent.len() >= 2 {
                                let span = now.seconds_since(recent[0]);
                                if span > 0.0 {
                                    (recent.len() - 1) as f64 / span
                                } else {
                                    0.0
                                }
                            } else {
                                0.0
                            };
                            times.record(camera, frame.captured_at);
                            feeds.tap.publish(&frame);
                            feeds.update(camera, |f| {
                                f.frame = Some(frame);
                                f.fps = fps;
                                f.error = None;
                                f.frames += 1;
                            });
                        }
                        Err(e) => feeds.update(camera, |f| {
                            f.refused += 1;
                            f.error = Some(e.to_string());
                        }),
                    },
                    Ok(None) => {}
                    Err(e) => feeds.update(camera, |f| {
                        f.error = Some(e.to_string());
                        f.fps = 0.0;
                    }),
                }
            }
            std::thread::sleep(poll_period);
        }
    })
}
