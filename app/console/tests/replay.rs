//! `srt-console replay LOG` on a record the runtime wrote: identical, then with one recorded
//! bit changed (the first diverging tick is named, exit status 1).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::process::Command;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};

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
use srt_runtime::record::{Record, Recorder};

/// Tools that sit where the last servo goal put them.
struct Follower {
    now: Arc<Mutex<Timestamp>>,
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

/// 100 ticks: armed, pressed, streaming chunks, released, stopped.
fn write_record(path: &std::path::Path) -> Record {
    let start = Bimanual::new(
        Pose::translation(0.01, 0.0, 0.1),
        Pose::translation(-0.01, 0.0, 0.1),
    );
    let now = Arc::new(Mutex::new(Timestamp::from_secs_f64(2.0)));
    let (events, _rx) = mpsc::sync_channel(10_000);
    let (mut control, handles) = ControlLoop::new(
        Box::new(Follower {
            now: Arc::clone(&now),
            pose: start,
        }),
        ControlConfig {
            realtime: false,
            ..ControlConfig::default()
        },
        events,
    )
    .unwrap();
    let (recorder, sink) = Recorder::create(path, &control.record_header(), 1024).unwrap();
    control.record_into(sink);
    let mut pose = start;
    let mut t = Timestamp::from_secs_f64(2.0);
    for i in 0..100_u32 {
        t = Timestamp::from_nanos(t.as_nanos() + 10_000_003);
        *now.lock().unwrap() = t;
        for c in CameraId::ALL {
            handles.camera_times.record(c, t);
        }
        if i == 1 {
            handles
                .send(ControlMessage::Gate(Request::Arm(PolicyInfo {
                    name: "cli".to_owned(),
                    id: PolicyId(9),
                    representation: ActionRepresentation::HybridRelative,
                    cameras: CameraId::ALL.to_vec(),
                })))
                .unwrap();
        }
        handles
            .send(ControlMessage::Deadman(DeadmanSample {
                source: DeadmanSource::Keyboard,
                held: (3..90).contains(&i),
                sampled_at: t,
            }))
            .unwrap();
        if i % 2 == 0 {
            if let Some(robot) = handles.snapshot().robot.as_ref() {
                pose = robot.measured_poses();
            }
            let targets: Vec<BimanualTarget> = (0..50)
                .map(|j| {
                    pose.map(|_, p| {
                        ArmTarget::new(Pose::translation(0.0001 * f64::from(j), 0.0, 0.0) * p, 0.3)
                    })
                })
                .collect();
            handles.chunks.put(TimedChunk {
                targets: targets.into(),
                observed_at: t,
                anchor_measured_at: Bimanual::new(t, t),
                frames_span_s: 0.0,
                policy: PolicyId(9),
                inferred_at: t,
                step_s: 0.01,
                sequence: u64::from(i),
            });
        }
        control.tick(t);
    }
    assert_eq!(control.state(), GateState::Holding);
    control.shutdown(t);
    drop(control);
    recorder.finish().unwrap();
    Record::read(path).unwrap()
}

fn replay(path: &std::path::Path) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_srt-console"))
        .arg("replay")
        .arg(path)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

#[test]
fn replay_prints_identical_or_the_first_diverging_tick() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("control.jsonl");
    let mut record = write_record(&path);
    let commands: usize = record.ticks.iter().map(|t| t.sent.len()).sum();
    assert!(commands > 150, "{commands} commands recorded");

    let (ok, text) = replay(&path);
    assert!(ok, "{text}");
    assert!(
        text.contains(&format!(
            "identical: {} ticks, {commands} commands",
            record.ticks.len()
        )),
        "{text}"
    );

    // One translation bit of one servo command, half-way through.
    let (tick, index) = (50..record.ticks.len())
        .find_map(|i| {
            record.ticks[i]
                .sent
                .iter()
                .position(|s| matches!(s.command.command, ArmCommand::ServoCp { .. }))
                .map(|j| (i, j))
        })
        .unwrap();
    if let ArmCommand::ServoCp {
        camera_from_tool, ..
    } = &mut record.ticks[tick].sent[index].command.command
    {
        let x = &mut camera_from_tool.translation.vector.x;
        *x = f64::from_bits(x.to_bits() ^ 1);
    }
    let changed = dir.path().join("changed.jsonl");
    record.write(&changed).unwrap();
    let (ok, text) = replay(&changed);
    assert!(!ok, "a changed record replays as identical: {text}");
    assert!(
        text.contains(&format!("diverges at tick {}", record.ticks[tick].tick))
            && text.contains(&format!("command {index}")),
        "{text}"
    );
}

#[test]
fn a_killed_console_s_record_replays_up_to_its_last_whole_tick_and_says_it_is_incomplete() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("control.jsonl");
    let record = write_record(&path);
    let text = std::fs::read_to_string(&path).unwrap();
    // Killed mid-write: the end line gone, the last tick's line cut half-way.
    let lines: Vec<&str> = text.lines().collect();
    let last_tick = lines[lines.len() - 2];
    let mut cut = lines[..lines.len() - 2].join("\n");
    cut.push('\n');
    cut.push_str(&last_tick[..last_tick.len() / 2]);
    let killed = dir.path().join("killed.jsonl");
    std::fs::write(&killed, cut).unwrap();

    let read = Record::read(&killed).unwrap();
    assert_eq!(read.ticks.len(), record.ticks.len() - 1);
    assert!(read.end.is_none());
    let (ok, text) = replay(&killed);
    assert!(
        !ok,
        "an incomplete record passes without --allow-incomplete: {text}"
    );
    assert!(
        text.contains(&format!("identical: {} ticks", record.ticks.len() - 1))
            && text.contains(&format!("line {} is incomplete", lines.len() - 1))
            && text.contains("no end line"),
        "{text}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_srt-console"))
        .args(["replay", "--allow-incomplete"])
        .arg(&killed)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");

    // A tick with a NaN (written as null): the ticks before it replay, and it is named.
    let mut lines: Vec<String> = text_lines(&path);
    let at = lines.len() / 2;
    // As the writer marks such a tick (the flag is left out when false).
    let marked = format!(
        "{},\"non_finite\":true}}",
        lines[at].strip_suffix('}').unwrap()
    );
    lines[at] = null_first_number(&marked);
    let nan = dir.path().join("nan.jsonl");
    std::fs::write(&nan, lines.join("\n") + "\n").unwrap();
    let read = Record::read(&nan).unwrap();
    assert_eq!(read.ticks.len(), at - 1, "the ticks before line {}", at + 1);
    assert!(read.end.is_some(), "the end line is still read");
    let (ok, text) = replay(&nan);
    assert!(!ok, "{text}");
    assert!(
        text.contains(&format!("line {} holds NaN or an infinity", at + 1)),
        "{text}"
    );
}

fn text_lines(path: &std::path::Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect()
}

/// The line with its first measured jaw angle written as `null`, as `serde_json` writes NaN.
fn null_first_number(line: &str) -> String {
    let key = "\"measured_jaw_rad\":";
    let at = line.find(key).expect("an arm state in the tick") + key.len();
    let end = at + line[at..].find([',', '}', ']']).unwrap();
    format!("{}null{}", &line[..at], &line[end..])
}
