//! The gamepad thread `srt-gamepad`: a gamepad (through gilrs) as a deadman source and as a
//! teleoperation input.
//!
//! The control loop treats the deadman as a heartbeat: a source counts as held only while
//! "held" samples keep arriving (each newer than 100 ms). So the thread sends a
//! [`DeadmanSource::Gamepad`] sample every poll period while it runs, held or not, and one
//! last not-held sample when it stops. The deadman is held only while a gamepad is connected
//! and the configured button is down: a disconnect, a stopped thread or a hung one all
//! release it (the last one by the heartbeat timing out).
//!
//! The logic is split from gilrs so that it is testable without hardware: gilrs events are
//! converted into [`PadEvent`]s, which [`GamepadReading::apply`] folds into a
//! [`GamepadState`]; [`deadman_sample`] turns a state into the sample the control loop gets.
//!
//! The teleoperation mapping, read from [`GamepadState`]: the sticks (with a radial deadzone),
//! the analog triggers `LeftTrigger2`/`RightTrigger2`, the jaw on `South` (open) and `East`
//! (close), and the clutch on `LeftTrigger` (L1).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use gilrs::{Axis, Button, EventType, GamepadId, Gilrs};
use srt_core::safety::{DeadmanSample, DeadmanSource};
use srt_core::time::{Clock, Timestamp};
use thiserror::Error;

use crate::bus::{StoppableThread, lock};

/// Every button a configuration may name, with its name (gilrs' own spelling).
pub const BUTTONS: [(&str, Button); 19] = [
    ("South", Button::South),
    ("East", Button::East),
    ("North", Button::North),
    ("West", Button::West),
    ("C", Button::C),
    ("Z", Button::Z),
    ("LeftTrigger", Button::LeftTrigger),
    ("LeftTrigger2", Button::LeftTrigger2),
    ("RightTrigger", Button::RightTrigger),
    ("RightTrigger2", Button::RightTrigger2),
    ("Select", Button::Select),
    ("Start", Button::Start),
    ("Mode", Button::Mode),
    ("LeftThumb", Button::LeftThumb),
    ("RightThumb", Button::RightThumb),
    ("DPadUp", Button::DPadUp),
    ("DPadDown", Button::DPadDown),
    ("DPadLeft", Button::DPadLeft),
    ("DPadRight", Button::DPadRight),
];

/// The button that opens the jaw.
pub const JAW_OPEN_BUTTON: Button = Button::South;
/// The button that closes the jaw.
pub const JAW_CLOSE_BUTTON: Button = Button::East;
/// The clutch button (L1).
pub const CLUTCH_BUTTON: Button = Button::LeftTrigger;

/// What went wrong with the gamepad.
#[derive(Debug, Error)]
pub enum GamepadError {
    /// A button name that gilrs does not have.
    #[error("unknown gamepad button `{name}`: expected one of {valid}")]
    UnknownButton {
        /// The name given.
        name: String,
        /// The valid names, comma-separated.
        valid: String,
    },
    /// A setting out of range.
    #[error("gamepad setting `{field}` is {value}: {expected}")]
    Config {
        /// Which setting.
        field: &'static str,
        /// Its value, as text.
        value: String,
        /// What it must be.
        expected: &'static str,
    },
    /// gilrs could not start (no udev, an unsupported platform, ...).
    #[error("gamepad input could not be initialised: {0}")]
    Init(String),
    /// The thread could not be started.
    #[error("could not start the gamepad thread: {0}")]
    Spawn(#[from] std::io::Error),
}

/// Parses a button by its gilrs name (`RightTrigger2`, `South`, ...), ignoring case.
pub fn parse_button(name: &str) -> Result<Button, GamepadError> {
    let trimmed = name.trim();
    BUTTONS
        .iter()
        .find(|(n, _)| n.eq_ignore_ascii_case(trimmed))
        .map(|&(_, b)| b)
        .ok_or_else(|| GamepadError::UnknownButton {
            name: name.to_owned(),
            valid: BUTTONS
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", "),
        })
}

/// The name of a button as [`parse_button`] reads it (`Unknown` for anything else).
pub fn button_name(button: Button) -> &'static str {
    BUTTONS
        .iter()
        .find(|&&(_, b)| b == button)
        .map_or("Unknown", |&(n, _)| n)
}

/// Settings of the gamepad thread.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GamepadConfig {
    /// The button that is the deadman (`[deadman] gamepad_button`).
    pub deadman_button: Button,
    /// How often gilrs is polled and a deadman sample is sent (10 ms).
    pub poll_period: Duration,
    /// Stick deflections below this (radially, of 1) read as zero (0.15).
    pub axis_deadzone: f32,
}

impl Default for GamepadConfig {
    fn default() -> Self {
        GamepadConfig {
            deadman_button: Button::RightTrigger2,
            poll_period: Duration::from_millis(10),
            axis_deadzone: 0.15,
        }
    }
}

impl GamepadConfig {
    /// The default settings with the deadman on the button named `name`.
    pub fn with_button_name(name: &str) -> Result<Self, GamepadError> {
        Ok(GamepadConfig {
            deadman_button: parse_button(name)?,
            ..GamepadConfig::default()
        })
    }

    /// Checks the settings: a real button, a poll period in 1..=40 ms (the heartbeat must beat
    /// well inside the control loop's 100 ms), a deadzone in `[0, 1)`.
    pub fn validate(&self) -> Result<(), GamepadError> {
        if self.deadman_button == Button::Unknown {
            return Err(GamepadError::Config {
                field: "deadman_button",
                value: "Unknown".to_owned(),
                expected: "must be a real button",
            });
        }
        if self.poll_period < Duration::from_millis(1) || self.poll_period > MAX_POLL_PERIOD {
            return Err(GamepadError::Config {
                field: "poll_period",
                value: format!("{:?}", self.poll_period),
                expected: "must be between 1 ms and 40 ms",
            });
        }
        if !(0.0..1.0).contains(&self.axis_deadzone) {
            return Err(GamepadError::Config {
                field: "axis_deadzone",
                value: self.axis_deadzone.to_string(),
                expected: "must be in [0, 1)",
            });
        }
        Ok(())
    }
}

/// The longest poll period: samples must arrive well inside the control loop's 100 ms.
const MAX_POLL_PERIOD: Duration = Duration::from_millis(40);

/// The latest reading, for the GUI and teleoperation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GamepadState {
    /// The connected gamepad's name; `None`: no gamepad connected.
    pub connected: Option<String>,
    /// The deadman button is down on a connected gamepad.
    pub deadman_held: bool,
    /// Left stick `[x, y]`, each in `[-1, 1]`, deadzone applied.
    pub left_stick: [f32; 2],
    /// Right stick `[x, y]`, each in `[-1, 1]`, deadzone applied.
    pub right_stick: [f32; 2],
    /// The analog triggers `[LeftTrigger2, RightTrigger2]`, each in `[0, 1]`.
    pub triggers: [f32; 2],
    /// The jaw-open button ([`JAW_OPEN_BUTTON`]) is down.
    pub jaw_open: bool,
    /// The jaw-close button ([`JAW_CLOSE_BUTTON`]) is down.
    pub jaw_close: bool,
    /// The clutch ([`CLUTCH_BUTTON`], L1) is down.
    pub clutch: bool,
    /// Why gamepad input is not working, if it is not.
    pub error: Option<String>,
}

impl GamepadState {
    /// The state to show when gamepad input is unavailable, with the reason.
    pub fn unavailable(error: &GamepadError) -> Self {
        GamepadState {
            error: Some(error.to_string()),
            ..GamepadState::default()
        }
    }

    /// One line for the operator: "no gamepad connected", the error, or the pad and its
    /// deadman.
    pub fn summary(&self) -> String {
        if let Some(e) = &self.error {
            return format!("gamepad unavailable: {e}");
        }
        match &self.connected {
            None => "no gamepad connected".to_owned(),
            Some(name) if self.deadman_held => format!("{name}: deadman held"),
            Some(name) => format!("{name}: deadman released"),
        }
    }
}

/// One gamepad event, independent of gilrs (so the fold is testable without hardware).
#[derive(Clone, Debug, PartialEq)]
pub enum PadEvent {
    /// A gamepad was connected (or found at start), with its name.
    Connected(String),
    /// The gamepad was disconnected.
    Disconnected,
    /// A button went down.
    ButtonPressed(Button),
    /// A button went up.
    ButtonReleased(Button),
    /// An analog button's value changed, in `[0, 1]` (the triggers).
    ButtonChanged(Button, f32),
    /// An axis changed, in `[-1, 1]`.
    AxisChanged(Axis, f32),
}

impl PadEvent {
    /// The event a gilrs event stands for; `None` for those that do not matter here.
    pub fn from_gilrs(event: &EventType, name: impl FnOnce() -> String) -> Option<PadEvent> {
        match *event {
            EventType::Connected => Some(PadEvent::Connected(name())),
            EventType::Disconnected => Some(PadEvent::Disconnected),
            EventType::ButtonPressed(b, _) => Some(PadEvent::ButtonPressed(b)),
            EventType::ButtonReleased(b, _) => Some(PadEvent::ButtonReleased(b)),
            EventType::ButtonChanged(b, v, _) => Some(PadEvent::ButtonChanged(b, v)),
            EventType::AxisChanged(a, v, _) => Some(PadEvent::AxisChanged(a, v)),
            EventType::ButtonRepeated(..)
            | EventType::Dropped
            | EventType::ForceFeedbackEffectCompleted => None,
            // gilrs' EventType is non-exhaustive: anything new is ignored.
            _ => None,
        }
    }
}

/// Folds [`PadEvent`]s into a [`GamepadState`].
#[derive(Clone, Debug, PartialEq)]
pub struct GamepadReading {
    deadman_button: Button,
    deadzone: f32,
    /// Raw stick values before the deadzone, `[left x, left y, right x, right y]`.
    raw_sticks: [f32; 4],
    state: GamepadState,
}

impl GamepadReading {
    /// A reading with no gamepad connected.
    pub fn new(config: &GamepadConfig) -> Self {
        GamepadReading {
            deadman_button: config.deadman_button,
            deadzone: config.axis_deadzone,
            raw_sticks: [0.0; 4],
            state: GamepadState::default(),
        }
    }

    /// The current state.
    pub fn state(&self) -> &GamepadState {
        &self.state
    }

    /// Applies one event. Input events without a connected gamepad are ignored; a
    /// disconnect clears everything, releasing the deadman at once.
    pub fn apply(&mut self, event: PadEvent) {
        match event {
            PadEvent::Connected(name) => {
                // A fresh pad starts released: a button already down when it appeared (taped
                // down, say) does not count until it is pressed again.
                self.raw_sticks = [0.0; 4];
                self.state = GamepadState {
                    connected: Some(name),
                    ..GamepadState::default()
                };
            }
            PadEvent::Disconnected => {
                self.raw_sticks = [0.0; 4];
                self.state = GamepadState::default();
            }
            _ if self.state.connected.is_none() => {}
            PadEvent::ButtonPressed(b) => self.set_button(b, true),
            PadEvent::ButtonReleased(b) => self.set_button(b, false),
            PadEvent::ButtonChanged(b, v) => {
                let v = if v.is_finite() {
                    v.clamp(0.0, 1.0)
                } else {
                    0.0
                };
                match b {
                    Button::LeftTrigger2 => self.state.triggers[0] = v,
                    Button::RightTrigger2 => self.state.triggers[1] = v,
                    _ => {}
                }
            }
            PadEvent::AxisChanged(a, v) => {
                let v = if v.is_finite() {
                    v.clamp(-1.0, 1.0)
                } else {
                    0.0
                };
                let slot = match a {
                    Axis::LeftStickX => 0,
                    Axis::LeftStickY => 1,
                    Axis::RightStickX => 2,
                    Axis::RightStickY => 3,
                    _ => return,
                };
                self.raw_sticks[slot] = v;
                let [lx, ly, rx, ry] = self.raw_sticks;
                self.state.left_stick = apply_deadzone([lx, ly], self.deadzone);
                self.state.right_stick = apply_deadzone([rx, ry], self.deadzone);
            }
        }
    }

    fn set_button(&mut self, button: Button, down: bool) {
        if button == self.deadman_button {
            self.state.deadman_held = down;
        }
        match button {
            JAW_OPEN_BUTTON => self.state.jaw_open = down,
            JAW_CLOSE_BUTTON => self.state.jaw_close = down,
            CLUTCH_BUTTON => self.state.clutch = down,
            _ => {}
        }
    }
}

/// A radial deadzone: deflections shorter than `deadzone` read as zero, longer ones are
/// rescaled so the output rises continuously from zero at the deadzone's edge to one at full
/// deflection (each component stays in `[-1, 1]`).
pub fn apply_deadzone(stick: [f32; 2], deadzone: f32) -> [f32; 2] {
    let [x, y] = stick;
    let magnitude = x.hypot(y);
    if !magnitude.is_finite() || magnitude <= deadzone || magnitude == 0.0 {
        return [0.0, 0.0];
    }
    let scaled = ((magnitude - deadzone) / (1.0 - deadzone)).min(1.0);
    let k = scaled / magnitude;
    [(x * k).clamp(-1.0, 1.0), (y * k).clamp(-1.0, 1.0)]
}

/// The deadman sample for `state` at `now`: held only with a gamepad connected, the deadman
/// button down and no error.
pub fn deadman_sample(state: &GamepadState, now: Timestamp) -> DeadmanSample {
    DeadmanSample {
        source: DeadmanSource::Gamepad,
        held: state.connected.is_some() && state.deadman_held && state.error.is_none(),
        sampled_at: now,
    }
}

/// The running gamepad thread.
pub struct GamepadThread {
    thread: StoppableThread,
    state: Arc<Mutex<GamepadState>>,
}

impl std::fmt::Debug for GamepadThread {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GamepadThread")
            .field("running", &self.thread.is_running())
            .field("state", &*lock(&self.state))
            .finish()
    }
}

impl GamepadThread {
    /// Starts gilrs on the thread `srt-gamepad` and returns once it is up (or failed to come
    /// up: [`GamepadError::Init`]). From then on, every `config.poll_period` the thread drains
    /// gilrs' events, updates the state and hands `sink` a [`DeadmanSource::Gamepad`] sample
    /// stamped by `clock`; `sink` must not block (the console passes a closure around
    /// `ControlHandles::send`). No gamepad connected is not an error: the state says so and
    /// the samples are not held.
    pub fn spawn(
        sink: impl Fn(DeadmanSample) + Send + 'static,
        clock: Arc<dyn Clock>,
        config: GamepadConfig,
    ) -> Result<GamepadThread, GamepadError> {
        config.validate()?;
        let state = Arc::new(Mutex::new(GamepadState::default()));
        let (ready_tx, ready_rx) = mpsc::sync_channel::<Result<(), String>>(1);
        let thread_state = Arc::clone(&state);
        let mut thread = StoppableThread::spawn("srt-gamepad", move |thread_stop| {
            // gilrs is created here because its context is not `Send`.
            let gilrs = match Gilrs::new() {
                Ok(g) => g,
                Err(gilrs::Error::NotImplemented(_)) => {
                    let _ = ready_tx.send(Err(
                        "gilrs does not support gamepads on this platform".to_owned()
                    ));
                    return;
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e.to_string()));
                    return;
                }
            };
            let _ = ready_tx.send(Ok(()));
            drop(ready_tx);
            run(
                gilrs,
                &sink,
                clock.as_ref(),
                &config,
                thread_stop,
                &thread_state,
            );
        })?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(GamepadThread { thread, state }),
            Ok(Err(e)) => {
                thread.stop();
                Err(GamepadError::Init(e))
            }
            Err(mpsc::RecvError) => {
                thread.stop();
                Err(GamepadError::Init(
                    "the gamepad thread ended while starting gilrs".to_owned(),
                ))
            }
        }
    }

    /// The latest reading. If the thread ended on its own (it should not), says so in
    /// `error`, with the deadman released.
    pub fn state(&self) -> GamepadState {
        if self.thread.ended_on_its_own() {
            return GamepadState {
                error: Some("the gamepad thread stopped unexpectedly".to_owned()),
                ..GamepadState::default()
            };
        }
        lock(&self.state).clone()
    }

    /// Stops the thread (it sends one last not-held sample) and waits for it.
    pub fn stop(&mut self) {
        self.thread.stop();
    }
}

/// The thread's body: poll, fold, publish, beat.
fn run(
    mut gilrs: Gilrs,
    sink: &dyn Fn(DeadmanSample),
    clock: &dyn Clock,
    config: &GamepadConfig,
    stop: &AtomicBool,
    shared: &Mutex<GamepadState>,
) {
    let mut reading = GamepadReading::new(config);
    // The pad whose events count; the first one found, then whichever connects next.
    let mut active: Option<GamepadId> = None;
    adopt_connected(&gilrs, &mut active, &mut reading);
    *lock(shared) = reading.state().clone();
    while !stop.load(Ordering::Relaxed) {
        while let Some(event) = gilrs.next_event() {
            if active.is_none() && event.event == EventType::Connected {
                active = Some(event.id);
            }
            if active != Some(event.id) {
                continue;
            }
            let name = || gilrs.gamepad(event.id).name().to_owned();
            let Some(pad_event) = PadEvent::from_gilrs(&event.event, name) else {
                continue;
            };
            let disconnected = pad_event == PadEvent::Disconnected;
            reading.apply(pad_event);
            if disconnected {
                // Release first (above), then fall over to another connected pad, if any.
                active = None;
                adopt_connected(&gilrs, &mut active, &mut reading);
            }
        }
        *lock(shared) = reading.state().clone();
        sink(deadman_sample(reading.state(), clock.now()));
        std::thread::sleep(config.poll_period);
    }
    // Release at once rather than leaving the control loop to time the heartbeat out.
    let released = GamepadState::default();
    sink(deadman_sample(&released, clock.now()));
    *lock(shared) = released;
}

/// With no active pad, makes the first connected one active (its buttons read released
/// until pressed).
fn adopt_connected(gilrs: &Gilrs, active: &mut Option<GamepadId>, reading: &mut GamepadReading) {
    if active.is_some() {
        return;
    }
    if let Some((id, pad)) = gilrs.gamepads().next() {
        *active = Some(id);
        reading.apply(PadEvent::Connected(pad.name().to_owned()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use srt_core::time::MonotonicClock;

    fn connected() -> GamepadReading {
        let mut r = GamepadReading::new(&GamepadConfig::default());
        r.apply(PadEvent::Connected("Test Pad".to_owned()));
        r
    }

    /// Exact to within rounding: the values under test are computed, not measured.
    #[track_caller]
    fn assert_near(actual: [f32; 2], expected: [f32; 2]) {
        let close = actual
            .iter()
            .zip(expected)
            .all(|(a, e)| (a - e).abs() <= 1e-6);
        assert!(close, "{actual:?} != {expected:?}");
    }

    fn t() -> Timestamp {
        Timestamp::from_secs_f64(1.0)
    }

    #[test]
    fn gamepad_parses_every_valid_button_name() {
        for (name, button) in BUTTONS {
            assert_eq!(parse_button(name).unwrap(), button);
            assert_eq!(button_name(button), name);
        }
        assert_eq!(
            parse_button("RightTrigger2").unwrap(),
            Button::RightTrigger2
        );
        assert_eq!(parse_button(" south ").unwrap(), Button::South);
        assert_eq!(
            GamepadConfig::with_button_name("LeftTrigger")
                .unwrap()
                .deadman_button,
            Button::LeftTrigger
        );
    }

    #[test]
    fn gamepad_rejects_unknown_button_names_listing_the_valid_ones() {
        for bad in ["RightTrigger3", "", "Unknown", "A"] {
            let e = parse_button(bad).unwrap_err();
            let text = e.to_string();
            assert!(matches!(e, GamepadError::UnknownButton { .. }), "{text}");
            assert!(text.contains(&format!("`{bad}`")), "{text}");
            assert!(text.contains("RightTrigger2"), "{text}");
            assert!(text.contains("South"), "{text}");
            assert!(text.contains("DPadRight"), "{text}");
        }
    }

    #[test]
    fn gamepad_config_validation() {
        assert!(GamepadConfig::default().validate().is_ok());
        let bad = [
            GamepadConfig {
                poll_period: Duration::ZERO,
                ..GamepadConfig::default()
            },
            GamepadConfig {
                poll_period: Duration::from_millis(100),
                ..GamepadConfig::default()
            },
            GamepadConfig {
                axis_deadzone: 1.0,
                ..GamepadConfig::default()
            },
            GamepadConfig {
                axis_deadzone: f32::NAN,
                ..GamepadConfig::default()
            },
            GamepadConfig {
                deadman_button: Button::Unknown,
                ..GamepadConfig::default()
            },
        ];
        for c in bad {
            let e = c.validate().unwrap_err();
            assert!(matches!(e, GamepadError::Config { .. }), "{e}");
        }
        let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
        let e = GamepadThread::spawn(|_| {}, clock, bad_config()).unwrap_err();
        assert!(e.to_string().contains("poll_period"), "{e}");
    }

    fn bad_config() -> GamepadConfig {
        GamepadConfig {
            poll_period: Duration::ZERO,
            ..GamepadConfig::default()
        }
    }

    #[test]
    fn gamepad_press_holds_and_release_releases_the_deadman() {
        let mut r = connected();
        assert!(!deadman_sample(r.state(), t()).held);
        r.apply(PadEvent::ButtonPressed(Button::RightTrigger2));
        assert!(r.state().deadman_held);
        let s = deadman_sample(r.state(), t());
        assert_eq!(
            s,
            DeadmanSample {
                source: DeadmanSource::Gamepad,
                held: true,
                sampled_at: t(),
            }
        );
        r.apply(PadEvent::ButtonReleased(Button::RightTrigger2));
        assert!(!r.state().deadman_held);
        assert!(!deadman_sample(r.state(), t()).held);
    }

    #[test]
    fn gamepad_other_buttons_do_not_hold_the_deadman() {
        let mut r = connected();
        for b in [
            Button::South,
            Button::East,
            Button::LeftTrigger,
            Button::Start,
        ] {
            r.apply(PadEvent::ButtonPressed(b));
        }
        // The analog value alone is not a press.
        r.apply(PadEvent::ButtonChanged(Button::RightTrigger2, 0.5));
        assert!(!r.state().deadman_held);
        assert!(!deadman_sample(r.state(), t()).held);
        assert!(r.state().jaw_open && r.state().jaw_close && r.state().clutch);
        assert_near(r.state().triggers, [0.0, 0.5]);
    }

    #[test]
    fn gamepad_disconnect_while_held_releases_at_once() {
        let mut r = connected();
        r.apply(PadEvent::ButtonPressed(Button::RightTrigger2));
        r.apply(PadEvent::ButtonPressed(Button::LeftTrigger));
        r.apply(PadEvent::AxisChanged(Axis::LeftStickX, 0.9));
        assert!(deadman_sample(r.state(), t()).held);
        r.apply(PadEvent::Disconnected);
        assert_eq!(r.state(), &GamepadState::default());
        assert!(!deadman_sample(r.state(), t()).held);
        // Events after the disconnect change nothing.
        r.apply(PadEvent::ButtonPressed(Button::RightTrigger2));
        assert!(!deadman_sample(r.state(), t()).held);
        // A reconnect starts released, even with the stick where it was.
        r.apply(PadEvent::Connected("Test Pad".to_owned()));
        assert!(!deadman_sample(r.state(), t()).held);
        assert_near(r.state().left_stick, [0.0, 0.0]);
    }

    #[test]
    fn gamepad_held_state_without_connection_or_with_error_is_not_held() {
        let not_connected = GamepadState {
            deadman_held: true,
            ..GamepadState::default()
        };
        assert!(!deadman_sample(&not_connected, t()).held);
        let errored = GamepadState {
            connected: Some("Pad".to_owned()),
            deadman_held: true,
            error: Some("broken".to_owned()),
            ..GamepadState::default()
        };
        assert!(!deadman_sample(&errored, t()).held);
    }

    #[test]
    fn gamepad_deadzone_zeroes_small_stick_values() {
        let mut r = connected();
        r.apply(PadEvent::AxisChanged(Axis::LeftStickX, 0.1));
        r.apply(PadEvent::AxisChanged(Axis::LeftStickY, -0.05));
        r.apply(PadEvent::AxisChanged(Axis::RightStickY, 0.14));
        assert_near(r.state().left_stick, [0.0, 0.0]);
        assert_near(r.state().right_stick, [0.0, 0.0]);
        // Beyond the deadzone: rescaled, continuous, full deflection reads one.
        r.apply(PadEvent::AxisChanged(Axis::RightStickY, 1.0));
        assert_near(r.state().right_stick, [0.0, 1.0]);
        r.apply(PadEvent::AxisChanged(Axis::LeftStickX, -0.575));
        r.apply(PadEvent::AxisChanged(Axis::LeftStickY, 0.0));
        let [x, y] = r.state().left_stick;
        assert!((x + 0.5).abs() < 1e-6 && y == 0.0, "{x} {y}");
        // Out-of-range and NaN input are clamped or zeroed.
        r.apply(PadEvent::AxisChanged(Axis::LeftStickX, 7.0));
        assert_near(r.state().left_stick, [1.0, 0.0]);
        r.apply(PadEvent::AxisChanged(Axis::LeftStickX, f32::NAN));
        assert_near(r.state().left_stick, [0.0, 0.0]);
        assert_near(apply_deadzone([0.1, 0.1], 0.15), [0.0, 0.0]);
        let [dx, dy] = apply_deadzone([0.2, 0.0], 0.15);
        assert!(dx > 0.0 && dx < 0.1 && dy == 0.0);
        // Triggers are clamped to [0, 1].
        r.apply(PadEvent::ButtonChanged(Button::LeftTrigger2, 1.5));
        assert_near(r.state().triggers, [1.0, 0.0]);
    }

    #[test]
    fn gamepad_converts_gilrs_events() {
        // (gilrs' `Code` cannot be built outside gilrs, so only these can be made here.)
        assert_eq!(
            PadEvent::from_gilrs(&EventType::Connected, || "Pad".to_owned()),
            Some(PadEvent::Connected("Pad".to_owned()))
        );
        assert_eq!(
            PadEvent::from_gilrs(&EventType::Disconnected, String::new),
            Some(PadEvent::Disconnected)
        );
        assert_eq!(PadEvent::from_gilrs(&EventType::Dropped, String::new), None);
    }

    #[test]
    fn gamepad_summary_reports_no_gamepad() {
        assert_eq!(GamepadState::default().summary(), "no gamepad connected");
        let e = GamepadError::Init("no udev".to_owned());
        let s = GamepadState::unavailable(&e);
        assert!(s.summary().contains("no udev"), "{}", s.summary());
        assert!(!deadman_sample(&s, t()).held);
    }

    #[test]
    fn gamepad_thread_runs_without_a_gamepad_and_beats_not_held() {
        let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
        let samples = Arc::new(Mutex::new(Vec::<DeadmanSample>::new()));
        let sink_samples = Arc::clone(&samples);
        let mut thread = match GamepadThread::spawn(
            move |s| lock(&sink_samples).push(s),
            Arc::clone(&clock),
            GamepadConfig::default(),
        ) {
            Ok(t) => t,
            Err(e) => panic!("the gamepad thread did not start: {e}"),
        };
        std::thread::sleep(Duration::from_millis(200));
        let state = thread.state();
        assert_eq!(state.connected, None, "{state:?}");
        assert_eq!(state.error, None, "{state:?}");
        assert!(!state.deadman_held);
        assert_eq!(state.summary(), "no gamepad connected");
        thread.stop();
        let shared = samples;
        let samples = lock(&shared).clone();
        assert!(samples.len() >= 5, "{} samples in 200 ms", samples.len());
        assert!(
            samples
                .iter()
                .all(|s| s.source == DeadmanSource::Gamepad && !s.held)
        );
        assert!(
            samples
                .windows(2)
                .all(|w| w[1].sampled_at.seconds_since(w[0].sampled_at) >= 0.0)
        );
        // Stopped: nothing more arrives, and the state reads released.
        let n = samples.len();
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(thread.state(), GamepadState::default());
        drop(thread);
        assert_eq!(lock(&shared).len(), n);
    }
}
