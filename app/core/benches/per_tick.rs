//! Per-control-tick costs of the motion core: decoding a chunk, ensembling 100 overlapping
//! chunks, and one safety-gate tick. The budget is a 10 ms control period; the goal is the
//! whole per-tick cost under 50 µs (0.5 %).
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{UnitQuaternion, Vector3};
use srt_core::backend::{ArmState, RobotState};
use srt_core::camera::CameraId;
use srt_core::execution::{ChunkExecutor, ExecutionMode, PolicyId, TimedChunk};
use srt_core::frames::{ArmId, ArmTarget, Bimanual, BimanualTarget, Pose, pose_from_parts};
use srt_core::representation::{
    ActionRepresentation, ActionVector, decode_chunk_into, encode_chunk_into,
};
use srt_core::safety::{
    DeadmanSample, DeadmanSource, PolicyInfo, Request, SafetyConfig, SafetyGate, TickInput,
};
use srt_core::time::Timestamp;

const CHUNK: usize = 100;
const STEP_S: f64 = 0.1;

fn pose(arm: ArmId, s: f64) -> Pose {
    let side = if arm == ArmId::Psm1 { 1.0 } else { -1.0 };
    pose_from_parts(
        Vector3::new(side * 0.03 + 0.0002 * s, 0.0001 * s, 0.12),
        UnitQuaternion::from_euler_angles(0.1 + 0.001 * s, -0.2, side * 0.3),
    )
}

fn target(s: f64) -> BimanualTarget {
    Bimanual::new(
        ArmTarget::new(pose(ArmId::Psm1, s), 0.3),
        ArmTarget::new(pose(ArmId::Psm2, s), 0.2),
    )
}

fn anchor() -> Bimanual<Pose> {
    Bimanual::new(pose(ArmId::Psm1, 0.0), pose(ArmId::Psm2, 0.0))
}

fn chunk_targets(start: usize) -> Arc<[BimanualTarget]> {
    (0..CHUNK).map(|j| target((start + j) as f64)).collect()
}

/// An executor holding 100 chunks, each predicting the step `now` falls in.
fn full_ensemble() -> (ChunkExecutor, Timestamp) {
    let mut ex = ChunkExecutor::new(ExecutionMode::default()).unwrap();
    for q in 0..CHUNK {
        let t = Timestamp::from_secs_f64(q as f64 * STEP_S);
        ex.push(TimedChunk {
            targets: chunk_targets(q),
            observed_at: t,
            anchor_measured_at: Bimanual::new(t, t),
            frames_span_s: 0.0,
            policy: PolicyId(1),
            inferred_at: t,
            step_s: STEP_S,
            sequence: q as u64,
        })
        .unwrap();
    }
    // Between steps 99 and 100, so both neighbouring steps are ensembled and interpolated.
    let now = Timestamp::from_secs_f64(99.5 * STEP_S);
    (ex, now)
}

fn robot(at: Timestamp, measured: &BimanualTarget) -> RobotState {
    let arm = |t: &ArmTarget| ArmState::ready(t.camera_from_tool, t.jaw_rad, at);
    RobotState {
        arms: Bimanual::new(arm(&measured.psm1), arm(&measured.psm2)),
        received_at: at,
        operator_present: None,
    }
}

/// A gate that is Running and streaming: connected, armed and pressed on three ticks just
/// before `now`.
fn running_gate(now: Timestamp, measured: &BimanualTarget) -> SafetyGate {
    let mut gate = SafetyGate::new(SafetyConfig::default()).unwrap();
    let policy = PolicyInfo {
        name: "bench".into(),
        id: PolicyId(1),
        representation: ActionRepresentation::HybridRelative,
        cameras: CameraId::ALL.to_vec(),
    };
    let mut tick = |at: Timestamp, deadman: bool, requests: &[Request]| {
        let frames: Vec<_> = CameraId::ALL.iter().map(|c| (*c, at)).collect();
        let robot = robot(at, measured);
        let sample = [DeadmanSample {
            source: DeadmanSource::Keyboard,
            held: deadman,
            sampled_at: at,
        }];
        gate.tick(&TickInput {
            now: at,
            robot: Some(&robot),
            deadman: &sample,
            camera_frames: &frames,
            candidate: None,
            policy_error: None,
            requests,
            teleop: None,
            scheduled: true,
            hold_refused: false,
            motion_refused: false,
            shaped: None,
        })
    };
    tick(now.add_secs_f64(-0.03), false, &[]);
    tick(now.add_secs_f64(-0.02), false, &[Request::Arm(policy)]);
    let out = tick(now.add_secs_f64(-0.01), true, &[]);
    assert_eq!(out.state, srt_core::safety::GateState::Running);
    gate
}

fn benches(c: &mut Criterion) {
    let chunk: Vec<BimanualTarget> = (0..CHUNK).map(|j| target(j as f64)).collect();
    let anchor = anchor();
    let mut group = c.benchmark_group("chunk_codec_100_bimanual");
    for rep in ActionRepresentation::ALL {
        let mut encoded: Vec<ActionVector> = Vec::with_capacity(CHUNK);
        let mut decoded: Vec<BimanualTarget> = Vec::with_capacity(CHUNK);
        group.bench_function(rep.id(), |b| {
            b.iter(|| {
                encode_chunk_into(rep, black_box(&anchor), black_box(&chunk), &mut encoded);
                decode_chunk_into(rep, &anchor, &encoded, &mut decoded).unwrap();
                black_box(&decoded);
            });
        });
    }
    group.finish();

    let (mut ex, now) = full_ensemble();
    assert_eq!(ex.target_at(now).unwrap().contributing_chunks, CHUNK);
    c.bench_function("ensemble_tick_100_chunks", |b| {
        b.iter(|| black_box(ex.target_at(black_box(now))));
    });

    let candidate = ex.target_at(now).unwrap();
    let mut gate = running_gate(now, &candidate.target);
    let frames: Vec<_> = CameraId::ALL.iter().map(|c| (*c, now)).collect();
    let robot = robot(now, &candidate.target);
    let sample = [DeadmanSample {
        source: DeadmanSource::Keyboard,
        held: true,
        sampled_at: now,
    }];
    let input = TickInput {
        now,
        robot: Some(&robot),
        deadman: &sample,
        camera_frames: &frames,
        candidate: Some(&candidate),
        policy_error: None,
        requests: &[],
        teleop: None,
        scheduled: true,
        hold_refused: false,
        motion_refused: false,
        shaped: None,
    };
    // The ensemble's oldest chunk is observed long before the gate's resume, which would make
    // it stale: re-stamp the candidate as observed now, so the tick streams.
    let mut fresh = candidate;
    fresh.newest_observed_at = now;
    fresh.oldest_observed_at = now;
    fresh.max_anchor_skew_s = 0.0;
    let input = TickInput {
        candidate: Some(&fresh),
        ..input
    };
    let out = gate.tick(&input);
    assert!(
        matches!(out.command, srt_core::safety::GateCommand::Servo(_)),
        "{out:?}"
    );
    c.bench_function("safety_gate_tick_running", |b| {
        b.iter(|| {
            let out = gate.tick(black_box(&input));
            gate.drain_events().for_each(drop);
            black_box(out)
        });
    });

    // The whole per-tick path with ensembling: decode one new chunk (ACT queries every
    // policy step; charged to every tick as the worst case), ensemble, gate.
    let rep = ActionRepresentation::HybridRelative;
    let mut encoded: Vec<ActionVector> = Vec::with_capacity(CHUNK);
    encode_chunk_into(rep, &anchor, &chunk, &mut encoded);
    let mut decoded: Vec<BimanualTarget> = Vec::with_capacity(CHUNK);
    c.bench_function("control_tick_total", |b| {
        b.iter(|| {
            decode_chunk_into(rep, black_box(&anchor), black_box(&encoded), &mut decoded).unwrap();
            let t = ex.target_at(black_box(now));
            let out = gate.tick(black_box(&input));
            gate.drain_events().for_each(drop);
            black_box((t, out, decoded.len()))
        });
    });
}

criterion_group!(per_tick, benches);
criterion_main!(per_tick);
