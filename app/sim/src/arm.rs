//! One simulated PSM: joint servos with backlash, the CRTK operating states, and the
//! controller that interprets commands through the REPORTED kinematics.

use srt_core::backend::OperatingState;

/// Maximum joint speeds of the simulated controller (yaw, pitch rad/s; insertion m/s; wrist
/// rad/s; jaw rad/s). `servo_cp` goals are meant to be reachable within a tick; these only
/// bound what a far goal does.
pub const MAX_JOINT_SPEED: [f64; 7] = [1.5, 1.5, 0.25, 6.0, 6.0, 6.0, 6.0];

/// How long homing takes at least, seconds (the dVRK's homing is a visible, slow move).
pub const HOMING_DURATION_S: f64 = 1.5;

/// One joint: a motor tracking a goal at bounded speed, and the output link coupled to it
/// through backlash (a dead band of ±`backlash`). The encoder reads the motor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointServo {
    /// Motor position, in true joint units.
    pub motor: f64,
    /// Output (true) joint position.
    pub output: f64,
    /// Motor goal, in true joint units.
    pub goal: f64,
    /// Backlash half-width.
    pub backlash: f64,
    /// Speed limit, joint unit per second.
    pub max_speed: f64,
}

impl JointServo {
    /// A joint at rest at `q` with the play centred.
    pub fn at_rest(q: f64, backlash: f64, max_speed: f64) -> JointServo {
        JointServo {
            motor: q,
            output: q,
            goal: q,
            backlash,
            max_speed,
        }
    }

    /// Advances by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        let max_step = self.max_speed * dt_s;
        self.motor += (self.goal - self.motor).clamp(-max_step, max_step);
        // The output only moves once the motor has taken up the play.
        let play = self.motor - self.output;
        if play > self.backlash {
            self.output = self.motor - self.backlash;
        } else if play < -self.backlash {
            self.output = self.motor + self.backlash;
        }
    }

    /// Places the output at `q` exactly (a ground-truth operation), keeping the current play.
    pub fn place_output(&mut self, q: f64) {
        let play = self.motor - self.output;
        self.output = q;
        self.motor = q + play;
        self.goal = self.motor;
    }
}

/// What an arm is doing, as CRTK would say it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArmMode {
    /// Not powered.
    Disabled,
    /// Powered, following goals (if homed).
    Enabled,
    /// Moving to the home configuration; busy until done.
    Homing {
        /// Time left, seconds.
        remaining_s: f64,
    },
    /// Faulted until re-enabled.
    Fault,
}

/// One simulated PSM (six joints and the jaw).
#[derive(Debug, Clone)]
pub struct SimPsm {
    /// Joint servos: yaw, pitch, insertion, roll, wrist pitch, wrist yaw, jaw.
    pub joints: [JointServo; 7],
    /// Homing offsets (`measured = motor + offset`).
    pub offsets: [f64; 7],
    /// Operating mode.
    pub mode: ArmMode,
    /// Whether the arm has been homed.
    pub homed: bool,
    /// The Cartesian goal being tracked, for `setpoint_cp`.
    pub setpoint: Option<srt_core::frames::Pose>,
    /// Reported-joint home configuration.
    pub home_q: [f64; 7],
    /// While the jaws close on an object: the angle they cannot close past, rad.
    pub jaw_block_rad: Option<f64>,
    /// Errors since the last poll.
    pub errors: Vec<String>,
    /// Warnings since the last poll.
    pub warnings: Vec<String>,
}

impl SimPsm {
    /// A disabled, unhomed arm resting with TRUE joints `q_true`.
    pub fn new(
        q_true: [f64; 7],
        offsets: [f64; 7],
        backlash: [f64; 7],
        home_q: [f64; 7],
    ) -> SimPsm {
        SimPsm {
            joints: std::array::from_fn(|i| {
                JointServo::at_rest(q_true[i], backlash[i], MAX_JOINT_SPEED[i])
            }),
            offsets,
            mode: ArmMode::Disabled,
            homed: false,
            setpoint: None,
            home_q,
            jaw_block_rad: None,
            errors: Vec::new(),
            warnings: Vec::new(),
        }
    }

    /// True joint values (what moves the tool in the world).
    pub fn true_q(&self) -> [f64; 7] {
        std::array::from_fn(|i| self.joints[i].output)
    }

    /// Measured joint values (motor encoders plus homing offsets).
    pub fn measured_q(&self) -> [f64; 7] {
        std::array::from_fn(|i| self.joints[i].motor + self.offsets[i])
    }

    /// Sets goals given in REPORTED joint units.
    pub fn set_goal_reported(&mut self, q_reported: &[f64; 7]) {
        for (i, joint) in self.joints.iter_mut().enumerate() {
            joint.goal = q_reported[i] - self.offsets[i];
        }
    }

    /// Stops where the motors are.
    pub fn hold(&mut self) {
        for joint in &mut self.joints {
            joint.goal = joint.motor;
        }
    }

    /// The CRTK operating state.
    pub fn operating_state(&self) -> OperatingState {
        match self.mode {
            ArmMode::Disabled => OperatingState::Disabled,
            ArmMode::Enabled | ArmMode::Homing { .. } => OperatingState::Enabled,
            ArmMode::Fault => OperatingState::Fault,
        }
    }

    /// Whether the arm is running a motion of its own.
    pub fn is_busy(&self) -> bool {
        matches!(self.mode, ArmMode::Homing { .. })
    }

    /// Whether it accepts `servo_cp`: enabled, homed, not busy.
    pub fn accepts_motion(&self) -> Result<(), String> {
        match self.mode {
            ArmMode::Disabled => Err("arm is disabled; enable it first".to_owned()),
            ArmMode::Fault => Err("arm is in FAULT; enable it to clear".to_owned()),
            ArmMode::Homing { .. } => Err("arm is homing".to_owned()),
            ArmMode::Enabled if !self.homed => Err("arm is not homed; home it first".to_owned()),
            ArmMode::Enabled => Ok(()),
        }
    }

    /// `enable`: powers the arm (and clears a fault), holding where it is.
    pub fn enable(&mut self) {
        self.hold();
        self.mode = ArmMode::Enabled;
    }

    /// `disable`: powers off; the joints stay where they are (brakes).
    pub fn disable(&mut self) {
        self.hold();
        self.setpoint = None;
        self.mode = ArmMode::Disabled;
    }

    /// `home`: moves to the home configuration. Refused unless enabled.
    pub fn home(&mut self) -> Result<(), String> {
        match self.mode {
            ArmMode::Enabled | ArmMode::Homing { .. } => {
                let home = self.home_q;
                self.set_goal_reported(&home);
                self.setpoint = None;
                self.mode = ArmMode::Homing {
                    remaining_s: HOMING_DURATION_S,
                };
                Ok(())
            }
            ArmMode::Disabled => Err("arm is disabled; enable it first".to_owned()),
            ArmMode::Fault => Err("arm is in FAULT; enable it to clear".to_owned()),
        }
    }

    /// A fault raised by the arm (or injected by a test): latches until `enable`.
    pub fn fault(&mut self, reason: String) {
        self.hold();
        self.setpoint = None;
        self.mode = ArmMode::Fault;
        self.errors.push(reason);
    }

    /// Advances the servos (and homing) by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        if matches!(self.mode, ArmMode::Disabled | ArmMode::Fault) {
            return;
        }
        for joint in &mut self.joints {
            joint.step(dt_s);
        }
        if let Some(block) = self.jaw_block_rad {
            // The object in the jaws stalls the jaw motor: neither the jaws nor the encoder
            // close past the contact angle (what the real arm's measured jaw shows).
            let jaw = &mut self.joints[6];
            jaw.output = jaw.output.max(block);
            jaw.motor = jaw.motor.max(block);
        }
        if let ArmMode::Homing { remaining_s } = self.mode {
            let arrived = self.joints.iter().all(|j| (j.goal - j.motor).abs() < 1e-9);
            let remaining_s = remaining_s - dt_s;
            self.mode = if arrived && remaining_s <= 0.0 {
                self.homed = true;
                ArmMode::Enabled
            } else {
                ArmMode::Homing { remaining_s }
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backlash_keeps_the_output_within_the_play_and_lags_on_reversal() {
        let mut j = JointServo::at_rest(0.0, 0.01, 1.0);
        j.goal = 0.1;
        for _ in 0..200 {
            j.step(0.001);
        }
        assert!((j.motor - 0.1).abs() < 1e-12);
        assert!((j.output - 0.09).abs() < 1e-12, "{}", j.output);
        // Reversing: the output does not move until the motor crosses the play.
        j.goal = 0.085;
        for _ in 0..200 {
            j.step(0.001);
        }
        assert!((j.output - 0.09).abs() < 1e-12, "{}", j.output);
        j.goal = 0.05;
        for _ in 0..200 {
            j.step(0.001);
        }
        assert!((j.output - 0.06).abs() < 1e-12, "{}", j.output);
    }

    #[test]
    fn a_blocked_jaw_stalls_at_the_contact_angle_and_opens_freely() {
        let mut arm = SimPsm::new(
            [0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.8],
            [0.0; 7],
            [0.0; 7],
            [0.0; 7],
        );
        arm.enable();
        arm.homed = true;
        arm.jaw_block_rad = Some(0.3);
        arm.set_goal_reported(&[0.0, 0.0, 0.1, 0.0, 0.0, 0.0, -0.5]);
        for _ in 0..1000 {
            arm.step(0.001);
        }
        assert!((arm.true_q()[6] - 0.3).abs() < 1e-12);
        assert!((arm.measured_q()[6] - 0.3).abs() < 1e-12);
        arm.set_goal_reported(&[0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0]);
        for _ in 0..1000 {
            arm.step(0.001);
        }
        assert!((arm.true_q()[6] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn speed_is_limited() {
        let mut j = JointServo::at_rest(0.0, 0.0, 2.0);
        j.goal = 1.0;
        j.step(0.1);
        assert!((j.motor - 0.2).abs() < 1e-12);
    }

    #[test]
    fn states_follow_enable_home_fault() {
        let mut arm = SimPsm::new(
            [0.0; 7],
            [0.0; 7],
            [0.0; 7],
            [0.0, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0],
        );
        assert_eq!(arm.operating_state(), OperatingState::Disabled);
        assert!(arm.accepts_motion().unwrap_err().contains("disabled"));
        assert!(arm.home().is_err());
        arm.enable();
        assert!(arm.accepts_motion().unwrap_err().contains("not homed"));
        arm.home().unwrap();
        assert!(arm.is_busy());
        let mut t = 0.0;
        while arm.is_busy() && t < 5.0 {
            arm.step(0.01);
            t += 0.01;
        }
        assert!(arm.homed && !arm.is_busy(), "homing took {t} s");
        assert!(t >= HOMING_DURATION_S - 1e-9, "{t}");
        assert!((arm.measured_q()[2] - 0.05).abs() < 1e-12);
        arm.accepts_motion().unwrap();
        arm.fault("motor current limit".to_owned());
        assert_eq!(arm.operating_state(), OperatingState::Fault);
        assert!(arm.accepts_motion().is_err());
        assert_eq!(arm.errors, vec!["motor current limit".to_owned()]);
        arm.enable();
        arm.accepts_motion().unwrap();
    }
}
