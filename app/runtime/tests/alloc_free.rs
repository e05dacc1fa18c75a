//! The real-time control loop allocates nothing in a steady Running tick (safety review,
//! defect 12): a counting global allocator counts every allocation the control thread makes
//! while it ticks, with chunks arriving, camera times, deadman heartbeats, a GUI-like reader
//! of the snapshot on another thread, the session log's channel draining, the control
//! record on and a recorder subscribed to the tap.

// A global allocator is the one way to count allocations; it only forwards to the system
// allocator and counts, per thread, in a thread-local cell.
#![allow(unsafe_code)]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

use srt_core::backend::{
    ArmCommand, ArmState, BackendError, RobotBackend, RobotCommand, RobotState,
};
use srt_core::camera::CameraId;
use srt_core::execution::{PolicyId, TimedChunk};
use srt_core::frames::{ArmTarget, Bimanual, BimanualTarget, Pose};
use srt_core::representation::ActionRepresentation;
use srt_core::safety::{DeadmanSample, DeadmanSource, GateState, PolicyInfo, Request};
use srt_core::time::Timestamp;
use srt_runtime::control::{ControlConfig, ControlLoop};
use srt_runtime::messages::ControlMessage;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: the thread-local may be gone while a thread exits.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every call forwards to `System` with the caller's own arguments.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

const POLICY: PolicyId = PolicyId(0xA110C);

/// A robot whose tools follow the last servo goal; building its state allocates nothing.
struct Follower {
    now: Arc<std::sync::Mutex<Timestamp>>,
    pose: Bimanual<Pose>,
}

impl RobotBackend for Follower {
    fn name(&self) -> &str {
        "follower"
    }
    fn latest_state(&mut self) -> Result<Option<RobotState>, BackendError> {
        let now = *self.now.lock().unwrap();
        Ok(Some(RobotState {
            arms: self.pose.map(|_, p| ArmState::ready(p, 0.3, now)),
            received_at: now,
            operator_present: None,
        }))
    }
    fn send(&mut self, command: RobotCommand) -> Result<(), BackendError> {
        if let ArmCommand::ServoCp {
            camera_from_tool, ..
        } = command.command
        {
            *self.pose.get_mut(command.arm) = camera_from_tool;
        }
        Ok(())
    }
}

#[test]
fn a_steady_running_tick_allocates_nothing() {
    let start = Bimanual::new(
        Pose::translation(0.01, 0.0, 0.1),
        Pose::translation(-0.01, 0.0, 0.1),
    );
    let now = Arc::new(std::sync::Mutex::new(Timestamp::from_secs_f64(1.0)));
    let (events_tx, events_rx) = mpsc::sync_channel(10_000);
    let (mut control, handles) = ControlLoop::new(
        Box::new(Follower {
            now: Arc::clone(&now),
            pose: start,
        }),
        ControlConfig {
            realtime: false,
            ..ControlConfig::default()
        },
        events_tx,
    )
    .unwrap();
    // Recording on, its writer on its own thread, and a recorder on the tap: neither may
    // make a tick allocate.
    let (recorder, sink) = srt_runtime::record::Recorder::to_writer(
        Box::new(std::io::sink()),
        &control.record_header(),
        1024,
    )
    .unwrap();
    control.record_into(sink);
    let tap = handles.tap.subscribe(10_000);

    // A GUI-like reader on its own thread, holding each snapshot for a moment.
    let stop = Arc::new(AtomicBool::new(false));
    let reader = {
        let handles = handles.clone();
        let stop = Arc::clone(&stop);
        std::thread::Builder::new()
            .name("fake-gui".to_owned())
            .spawn(move || {
                let mut running = 0_u64;
                // Until stopped, and at least until it has seen the loop running once (a
                // loaded machine may not schedule this thread during the measured ticks).
                while !stop.load(Ordering::Relaxed) || running == 0 {
                    let s = handles.snapshot();
                    running += u64::from(s.gate.state == GateState::Running);
                    std::thread::sleep(std::time::Duration::from_micros(300));
                }
                running
            })
            .unwrap()
    };

    // Chunks made ahead of time (inference allocates them on its own thread): 1 s of 20 ms
    // queries, each moving 0.1 mm per 10 ms step from where the robot will be.
    let mut t = 1.0_f64;
    let tick = |control: &mut ControlLoop, held: bool, t: &mut f64| {
        *t += 0.01;
        let at = Timestamp::from_secs_f64(*t);
        *now.lock().unwrap() = at;
        for c in CameraId::ALL {
            handles.camera_times.record(c, at);
        }
        handles
            .send(ControlMessage::Deadman(DeadmanSample {
                source: DeadmanSource::Keyboard,
                held,
                sampled_at: at,
            }))
            .unwrap();
        let before = allocations();
        let state = control.tick(at);
        (state, allocations() - before)
    };
    let chunk_at = |t: f64, from: &Bimanual<Pose>, sequence: u64| -> TimedChunk {
        let at = Timestamp::from_secs_f64(t);
        let targets: Vec<BimanualTarget> = (0..50)
            .map(|j| {
                from.map(|_, p| {
                    ArmTarget::new(Pose::translation(0.0001 * f64::from(j), 0.0, 0.0) * p, 0.3)
                })
            })
            .collect();
        TimedChunk {
            targets: targets.into(),
            observed_at: at,
            anchor_measured_at: Bimanual::new(at, at),
            frames_span_s: 0.0,
            policy: POLICY,
            inferred_at: at,
            step_s: 0.01,
            sequence,
        }
    };

    tick(&mut control, false, &mut t);
    handles
        .send(ControlMessage::Gate(Request::Arm(PolicyInfo {
            name: "alloc".to_owned(),
            id: POLICY,
            representation: ActionRepresentation::HybridRelative,
            cameras: CameraId::ALL.to_vec(),
        })))
        .unwrap();
    assert_eq!(tick(&mut control, false, &mut t).0, GateState::Armed);
    assert_eq!(tick(&mut control, true, &mut t).0, GateState::Running);
    // Warm up: buffers grow to size, the resume ramp ends, the session log sees the events.
    let mut sequence = 0;
    let mut robot_x = 0.0;
    for i in 0..200 {
        if i % 2 == 0 {
            let from = handles.snapshot().robot.as_ref().unwrap().measured_poses();
            robot_x = from.psm1.translation.x;
            handles.chunks.put(chunk_at(t + 0.01, &from, sequence));
            sequence += 1;
        }
        let (state, _) = tick(&mut control, true, &mut t);
        let gate = &handles.snapshot().gate;
        assert_eq!(state, GateState::Running, "warm-up tick {i}: {gate:?}");
        while events_rx.try_recv().is_ok() {}
    }
    // Measured: 300 Running ticks, a new chunk every other tick, a release and a new press
    // in the middle (so the resume blend's ticks are measured too). Ticks that log an event
    // (a state change, a press) may allocate its text; every other one may not.
    let mut allocating_ticks = Vec::new();
    let mut checked = 0;
    let servos_before = handles.snapshot().servo_commands;
    for i in 0..320 {
        let released = (150..160).contains(&i);
        if i % 2 == 0 {
            let from = handles.snapshot().robot.as_ref().unwrap().measured_poses();
            handles.chunks.put(chunk_at(t + 0.01, &from, sequence));
            sequence += 1;
        }
        let (state, allocated) = tick(&mut control, !released, &mut t);
        let expected = if released {
            GateState::Holding
        } else {
            GateState::Running
        };
        if state != expected {
            panic!("measured tick {i}: {:?}", handles.snapshot().gate);
        }
        let mut events = 0;
        while events_rx.try_recv().is_ok() {
            events += 1;
        }
        if events == 0 && !released {
            checked += 1;
            if allocated > 0 {
                allocating_ticks.push((i, allocated));
            }
        }
    }
    assert!(checked >= 295, "only {checked} ticks checked");
    stop.store(true, Ordering::Relaxed);
    let running_seen = reader.join().unwrap();
    let snapshot = handles.snapshot();
    assert!(
        snapshot.servo_commands - servos_before >= 290,
        "it streamed: {} servo commands",
        snapshot.servo_commands - servos_before
    );
    assert!(
        snapshot
            .robot
            .as_ref()
            .unwrap()
            .measured_poses()
            .psm1
            .translation
            .x
            > robot_x + 0.01,
        "the robot moved"
    );
    assert!(running_seen > 0, "the reader saw the loop running");
    assert!(
        tap.try_iter().count() > 600,
        "the tap saw states and commands"
    );
    assert_eq!(tap.dropped(), 0);
    drop(control);
    let summary = recorder.finish().unwrap();
    assert_eq!(summary.end.dropped, 0, "every tick recorded");
    assert!(
        summary.end.ticks >= 520,
        "{} ticks recorded",
        summary.end.ticks
    );
    assert!(
        allocating_ticks.is_empty(),
        "steady Running ticks that allocated (tick, allocations): {allocating_ticks:?}; \
         snapshot copies because every buffer was held: {}, swaps deferred: {}",
        handles.snapshot.fallback_allocations(),
        handles.snapshot.deferred()
    );
}
