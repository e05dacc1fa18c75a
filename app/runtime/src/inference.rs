//! The inference thread `srt-inference`: holds the loaded [`Policy`], answers the control
//! loop's query requests with its chunks, and keeps what the GUI shows about it (its
//! summary, live latency, the newest chunks for the overlays).
//!
//! A policy may take a while to answer (the simulator's knot expert rehearses for seconds):
//! this thread may wait, the control loop never does. Loading happens on a thread of its own
//! (`srt-policy-load`), so the current policy keeps serving until the new one is ready, and
//! a load that fails leaves it in place and says why.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use srt_core::execution::check_timing;
use srt_core::time::Clock;
use srt_policy::runtime::RuntimeOptions;

use crate::bus::{Latest, StoppableThread, lock, quantile};
use crate::cameras::Feeds;
use crate::control::ControlHandles;
use crate::factory::ExpertSource;
use crate::messages::{DisplayChunk, InferenceStatus, Latency, PolicySource, QueryRequest};
use crate::policy::{BundlePolicy, Outcome, Policy, PolicyDescription, PolicyError, QueryInput};

/// What the thread is told.
#[derive(Debug)]
enum Command {
    Load(PolicySource),
    Unload,
}

/// The thread's handles.
pub struct InferenceThread {
    /// First, so that dropping stops the thread before its command channel closes.
    thread: StoppableThread,
    commands: SyncSender<Command>,
    status: Arc<Mutex<InferenceStatus>>,
}

/// What inference reads.
#[derive(Clone)]
pub struct InferenceContext {
    /// The control loop's handles (queries in, chunks out, state history).
    pub control: ControlHandles,
    /// The cameras' newest frames.
    pub feeds: Arc<Feeds>,
    /// The backend's own expert policy, if it has one (the simulator's scripted expert).
    pub expert: Option<Arc<dyn ExpertSource>>,
    /// Seed of a bundle's noise.
    pub seed: u64,
    /// How sessions are made.
    pub runtime: RuntimeOptions,
    /// DDIM steps (0: the bundle's own).
    pub ddim_steps: u32,
    /// The control clock.
    pub clock: Arc<dyn Clock>,
    /// A query whose frames were captured further apart than this is refused, seconds
    /// (the gate's `max_frame_skew_s`).
    pub max_frame_skew_s: f64,
    /// The gate's chunk age limit, seconds: a policy whose chunks cannot be executed
    /// within it is refused at load, with the reason.
    pub max_chunk_age_s: f64,
}

impl InferenceThread {
    /// Starts `srt-inference`.
    pub fn spawn(context: InferenceContext) -> std::io::Result<InferenceThread> {
        let (commands, rx) = mpsc::sync_channel(16);
        let status = Arc::new(Mutex::new(InferenceStatus::default()));
        let thread_status = Arc::clone(&status);
        let thread = StoppableThread::spawn("srt-inference", move |stop| {
            run(&context, &rx, &thread_status, stop);
        })?;
        Ok(InferenceThread {
            thread,
            commands,
            status,
        })
    }

    /// Loads a policy; the current one serves until it is ready, and stays if it fails. The
    /// result shows in the status.
    pub fn load(&self, source: PolicySource) {
        lock(&self.status).loading = Some(source.label());
        let _ = self.commands.try_send(Command::Load(source));
    }

    /// Unloads the policy.
    pub fn unload(&self) {
        let _ = self.commands.try_send(Command::Unload);
    }

    /// A copy of the status.
    pub fn status(&self) -> InferenceStatus {
        lock(&self.status).clone()
    }

    /// Stops the thread (after its current query) and waits for it.
    pub fn stop(&mut self) {
        self.thread.stop();
    }
}

/// A policy being loaded on `srt-policy-load`.
struct Loading {
    source: PolicySource,
    /// Unloaded while it ran: its result is dropped (a later Load does not undo this).
    cancelled: bool,
    result: Receiver<Result<Box<dyn Policy>, PolicyError>>,
    thread: JoinHandle<()>,
}

fn start_loading(context: &InferenceContext, source: PolicySource) -> Result<Loading, PolicyError> {
    let (tx, result) = mpsc::sync_channel(1);
    let loader_context = context.clone();
    let loader_source = source.clone();
    let thread = std::thread::Builder::new()
        .name("srt-policy-load".to_owned())
        .spawn(move || {
            let loaded = load(&loader_context, &loader_source).and_then(|p| {
                check_executable(&loader_context, p.description())?;
                Ok(p)
            });
            let _ = tx.send(loaded);
        })
        .map_err(PolicyError::Thread)?;
    Ok(Loading {
        source,
        cancelled: false,
        result,
        thread,
    })
}

fn run(
    context: &InferenceContext,
    commands: &Receiver<Command>,
    status: &Mutex<InferenceStatus>,
    stop: &AtomicBool,
) {
    let mut policy: Option<Box<dyn Policy>> = None;
    let mut loading: Option<Loading> = None;
    // A load asked for while another runs: the newest wins, and the one running is then
    // superseded (its result dropped: the current policy serves until the newest is ready).
    let mut pending: Option<PolicySource> = None;
    let mut sequence = 0_u64;
    let mut durations_ms: VecDeque<f64> = VecDeque::new();
    let queries: &Latest<QueryRequest> = &context.control.queries;
    while !stop.load(Ordering::Relaxed) {
        match commands.try_recv() {
            Ok(Command::Load(source)) => pending = Some(source),
            Ok(Command::Unload) => {
                policy = None;
                pending = None;
                if let Some(l) = &mut loading {
                    l.cancelled = true;
                }
                let mut s = lock(status);
                s.loaded = None;
                s.loaded_source = None;
                s.latest = None;
                s.ghosts.clear();
                continue;
            }
            Err(TryRecvError::Empty | TryRecvError::Disconnected) => {}
        }
        if loading.is_none()
            && let Some(source) = pending.take()
        {
            match start_loading(context, source.clone()) {
                Ok(l) => {
                    // Said here too, not only by the caller: a load that finished between
                    // the caller's word and this one cleared it.
                    lock(status).loading = Some(source.label());
                    loading = Some(l);
                }
                Err(reason) => {
                    let mut s = lock(status);
                    s.loading = None;
                    s.rejected = Some((source, reason.to_string()));
                }
            }
        }
        let finished = loading.as_ref().and_then(|l| match l.result.try_recv() {
            Ok(result) => Some(result),
            // The loader is gone without an answer: it panicked (its message below).
            Err(TryRecvError::Disconnected) => {
                Some(Err(PolicyError::LoaderPanicked(String::new())))
            }
            Err(TryRecvError::Empty) => None,
        });
        if let Some(mut result) = finished {
            let Some(l) = loading.take() else { continue };
            if let Err(payload) = l.thread.join()
                && let Err(PolicyError::LoaderPanicked(message)) = &mut result
            {
                *message = payload
                    .downcast_ref::<&str>()
                    .map(|s| (*s).to_owned())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "no message".to_owned());
            }
            // Asked for again while it loaded: this result is the newest selection's.
            if pending.as_ref() == Some(&l.source) {
                pending = None;
            }
            let mut s = lock(status);
            if pending.is_none() {
                s.loading = None;
            }
            if l.cancelled || pending.is_some() {
                // Unloaded, or superseded by a newer selection: never swapped in.
                continue;
            }
            match result {
                Ok(p) => {
                    // The swap: the new policy serves from the next query on.
                    s.loaded = Some(p.description().clone());
                    s.loaded_source = Some(l.source);
                    s.rejected = None;
                    s.latest = None;
                    s.ghosts.clear();
                    s.phase = None;
                    s.task_report = None;
                    durations_ms.clear();
                    s.latency = Latency::default();
                    policy = Some(p);
                }
                Err(reason) => s.rejected = Some((l.source, reason.to_string())),
            }
            continue;
        }
        let Some(request) = queries.take() else {
            std::thread::sleep(Duration::from_millis(2));
            continue;
        };
        let Some(p) = policy.as_mut() else {
            continue;
        };
        let started = context.clock.now();
        let outcome = p.query(&QueryInput {
            request: &request,
            feeds: &context.feeds,
            history: &context.control.history,
            clock: context.clock.as_ref(),
            max_frame_skew_s: context.max_frame_skew_s,
            sequence,
        });
        let finished = context.clock.now();
        match outcome {
            Outcome::Chunk(chunk, notes) => {
                sequence += 1;
                let ms = finished.seconds_since(started) * 1e3;
                if durations_ms.len() >= 200 {
                    durations_ms.pop_front();
                }
                durations_ms.push_back(ms);
                let display = DisplayChunk {
                    targets: Arc::clone(&chunk.targets),
                    observed_at: chunk.observed_at,
                    purpose: request.purpose,
                };
                context.control.chunks.put(chunk);
                let mut s = lock(status);
                s.latency = Latency {
                    median_ms: quantile(durations_ms.iter().copied(), 0.5),
                    p95_ms: quantile(durations_ms.iter().copied(), 0.95),
                    last_ms: ms,
                    queries: s.latency.queries + 1,
                };
                if let Some(old) = s.latest.replace(display) {
                    s.ghosts.push_front(old);
                    s.ghosts.truncate(6);
                }
                s.waiting_for = None;
                if let Some(notes) = notes {
                    s.phase = Some(notes.phase);
                    s.task_report = Some(notes.predicted);
                }
            }
            Outcome::Waiting(why) => {
                lock(status).waiting_for = Some(why);
                std::thread::sleep(Duration::from_millis(5));
            }
            Outcome::Failed(error) => {
                let why = error.to_string();
                // Its own queue: a good chunk after it can never replace it.
                context.control.failures.push(why.clone());
                lock(status).waiting_for = Some(why);
            }
        }
    }
    if let Some(l) = loading {
        let _ = l.thread.join();
    }
}

fn load(context: &InferenceContext, source: &PolicySource) -> Result<Box<dyn Policy>, PolicyError> {
    match source {
        PolicySource::Scripted { representation } => {
            let Some(expert) = &context.expert else {
                return Err(PolicyError::NoExpert);
            };
            expert.load(*representation)
        }
        PolicySource::Bundle { dir } => {
            BundlePolicy::load(dir, &context.runtime, context.ddim_steps, context.seed)
                .map(|p| Box::new(p) as Box<dyn Policy>)
        }
    }
}

/// Refuses a policy whose chunks the gate could not execute within its chunk age limit.
fn check_executable(context: &InferenceContext, d: &PolicyDescription) -> Result<(), PolicyError> {
    // A typical query on this console: the scripted expert's rollout or a tiny bundle.
    let expected_latency_s = 0.05;
    check_timing(
        d.execution,
        1.0 / d.fps,
        d.chunk_len,
        context.max_chunk_age_s,
        expected_latency_s,
    )
    .map(|_| ())
    .map_err(|reason| PolicyError::NotExecutable {
        name: d.info.name.clone(),
        reason,
    })
}
