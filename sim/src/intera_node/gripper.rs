//! The MuJoCo 2F-85 behind the Robotiq register map, so a Modbus RTU client drives the simulated
//! fingers exactly as it drives the real gripper.
//!
//! The register logic (activation, faults, position echo, the finger motion profile at the
//! requested speed) is `rpx_robot::robotiq::device::Model`, the same state machine as the
//! stand-alone simulated gripper, with no object of its own: its opening is the *setpoint* the
//! MuJoCo finger actuator follows. What the gripper reports comes from the physics: gPO from the
//! distance between the MuJoCo finger pads, and gOBJ from whether the fingers reached the request or stalled short
//! of it (an object between them), as the real gripper decides it.
//!
//! ```
//! use std::time::Instant;
//! use rpx_robot::robotiq::{device::DeviceModel, Request};
//! use rpx_sim::intera_node::gripper::MujocoGripper;
//! let mut g = MujocoGripper::new(Instant::now());
//! g.write(Request::activate(), Instant::now());
//! assert!(g.setpoint_closed(Instant::now()) < 1e-9); // open until told otherwise
//! ```

use std::time::{Duration, Instant};

use rpx_robot::robotiq::device::{DeviceConfig, DeviceModel, Model};
use rpx_robot::robotiq::registers::{self, STROKE_MM};
use rpx_robot::robotiq::{ActivationStatus, ObjectStatus, Request, Status};

/// Opening within this of the request counts as "at position" (mm).
const AT_POSITION_MM: f64 = 1.5;
/// Fingers slower than this are stalled (mm/s).
const STALL_MM_S: f64 = 3.0;
/// ... for this long before gOBJ reports contact.
const STALL_TIME: Duration = Duration::from_millis(60);

/// The register map over the simulated fingers; shared (behind a mutex) by the Modbus server
/// and the physics loop.
#[derive(Debug, Clone)]
pub struct MujocoGripper {
    regs: Model,
    measured_mm: f64,
    speed_mm_s: f64,
    stalled_since: Option<Instant>,
    /// Modbus requests served (reads and writes), for the node's report.
    pub requests: usize,
}

impl MujocoGripper {
    pub fn new(now: Instant) -> Self {
        let cfg = DeviceConfig { object_width_mm: None, ..DeviceConfig::default() };
        Self { regs: Model::new(cfg, now), measured_mm: STROKE_MM, speed_mm_s: 0.0, stalled_since: None, requests: 0 }
    }

    /// The command for the MuJoCo actuator at `now`: 0 = open … 1 = closed (the motion profile
    /// of the request, advanced to `now`).
    pub fn setpoint_closed(&mut self, now: Instant) -> f64 {
        self.regs.advance(now);
        1.0 - self.regs.opening_mm() / STROKE_MM
    }

    /// What the physics measured: the opening between the finger pads (mm) and its rate of
    /// change (mm/s).
    pub fn measured(&mut self, opening_mm: f64, speed_mm_s: f64, now: Instant) {
        self.measured_mm = opening_mm.clamp(0.0, STROKE_MM);
        self.speed_mm_s = speed_mm_s.abs();
        if self.speed_mm_s < STALL_MM_S {
            self.stalled_since.get_or_insert(now);
        } else {
            self.stalled_since = None;
        }
    }

    pub fn measured_mm(&self) -> f64 {
        self.measured_mm
    }
}

impl DeviceModel for MujocoGripper {
    fn write(&mut self, r: Request, now: Instant) {
        self.requests += 1;
        // A new motion starts moving: forget an old stall.
        let prev = self.regs.request();
        if r.go_to && (prev.position != r.position || !prev.go_to) {
            self.stalled_since = None;
        }
        self.regs.write(r, now);
    }

    fn status(&mut self, now: Instant) -> Status {
        self.requests += 1;
        let mut s = self.regs.status(now);
        s.position = registers::mm_to_position(self.measured_mm).unwrap_or(0);
        let req = self.regs.request();
        let going = req.go_to && s.activation == ActivationStatus::Complete;
        if !going {
            s.object = ObjectStatus::Moving;
            return s;
        }
        let target = registers::position_to_mm(req.position);
        let profile_done = (self.regs.opening_mm() - target).abs() < 1e-6;
        let stalled = self.stalled_since.is_some_and(|t| now.saturating_duration_since(t) >= STALL_TIME);
        s.object = if (self.measured_mm - target).abs() <= AT_POSITION_MM {
            ObjectStatus::AtPosition
        } else if profile_done && stalled {
            if self.measured_mm > target {
                ObjectStatus::ContactClosing
            } else {
                ObjectStatus::ContactOpening
            }
        } else {
            ObjectStatus::Moving
        };
        s
    }

    fn request(&self) -> Request {
        self.regs.request()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    #[test]
    fn reports_contact_when_the_fingers_stall_short_of_the_request() {
        let t0 = Instant::now();
        let mut g = MujocoGripper::new(t0);
        g.write(Request::activate(), t0);
        assert_eq!(g.status(ms(t0, 400)).activation, ActivationStatus::Complete);
        g.write(Request::go_to(255, 255, 128), ms(t0, 400));
        // The setpoint closes at 150 mm/s: 85 mm take ~0.57 s.
        let half = g.setpoint_closed(ms(t0, 683));
        assert!((half - 0.5).abs() < 0.02, "{half}");
        assert!((g.setpoint_closed(ms(t0, 1100)) - 1.0).abs() < 1e-9);
        // The fingers stopped on a 66 mm object.
        g.measured(66.0, 0.5, ms(t0, 1100));
        assert_eq!(g.status(ms(t0, 1120)).object, ObjectStatus::Moving, "not stalled long enough yet");
        let s = g.status(ms(t0, 1200));
        assert_eq!(s.object, ObjectStatus::ContactClosing);
        assert!((s.opening_mm() - 66.0).abs() < 0.5, "{}", s.opening_mm());
        // Open again: moving fast is not a stall; then the fingers reach the request.
        g.write(Request::go_to(0, 255, 128), ms(t0, 1300));
        g.measured(70.0, 150.0, ms(t0, 1400));
        assert_eq!(g.status(ms(t0, 1500)).object, ObjectStatus::Moving);
        g.measured(85.0, 0.0, ms(t0, 2000));
        assert_eq!(g.status(ms(t0, 2100)).object, ObjectStatus::AtPosition);
    }
}
