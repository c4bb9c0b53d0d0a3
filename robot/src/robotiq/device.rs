//! A simulated Robotiq 2F-85: a Modbus RTU server on a serial device with the gripper's register
//! map, driving a kinematic finger model.
//!
//! The model (not MuJoCo; a kinematic first-order model is enough to exercise the protocol):
//! the opening moves toward the requested opening at the requested speed (20–150 mm/s) over the
//! 0–85 mm stroke; activation takes `activation_time`; when closing past `object_width_mm` the
//! fingers stop there and report gOBJ = 2 (contact while closing). Current is ~100 mA while moving
//! and grows with the force request while gripping. State advances lazily on each request, from
//! the wall clock.
//!
//! ```no_run
//! use rpx_robot::robotiq::device::{serve, DeviceConfig};
//! // Blocks, answering slave 9 on the pty (e.g. one end of `socat pty,raw,echo=0 pty,raw,echo=0`).
//! serve("/dev/pts/7", DeviceConfig { object_width_mm: Some(30.0), ..Default::default() })?;
//! # Ok::<(), std::io::Error>(())
//! ```

use std::future::{ready, Ready};
use std::io;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio_modbus::server::Service;
use tokio_modbus::{ExceptionCode, Request as MbRequest, Response as MbResponse, SlaveRequest};

use super::registers::{
    self, ActivationStatus, Fault, ObjectStatus, Request, Status, BAUD_RATE, INPUT_REGISTER,
    OUTPUT_REGISTER, REGISTER_COUNT, SLAVE_ID,
};

/// Settings of the simulated gripper.
#[derive(Debug, Clone)]
pub struct DeviceConfig {
    pub slave: u8,
    pub baud: u32,
    /// Width of an object between the fingers; closing stops there with contact.
    pub object_width_mm: Option<f64>,
    /// Time from rACT 0 → 1 to gSTA = activation complete (the real one takes a few seconds).
    pub activation_time: Duration,
    /// Opening at power-up.
    pub initial_opening_mm: f64,
}

impl Default for DeviceConfig {
    fn default() -> Self {
        Self {
            slave: SLAVE_ID,
            baud: BAUD_RATE,
            object_width_mm: None,
            activation_time: Duration::from_millis(300),
            initial_opening_mm: registers::STROKE_MM,
        }
    }
}

/// The finger model and register state, advanced with explicit times (testable without a clock).
#[derive(Debug, Clone)]
pub struct Model {
    config: DeviceConfig,
    request: Request,
    opening_mm: f64,
    activation: ActivationStatus,
    activation_started: Option<Instant>,
    object: ObjectStatus,
    fault: Fault,
    echo_position: u8,
    last: Instant,
}

impl Model {
    pub fn new(config: DeviceConfig, now: Instant) -> Self {
        let opening_mm = config.initial_opening_mm.clamp(0.0, registers::STROKE_MM);
        Self {
            config,
            request: Request::reset(),
            opening_mm,
            activation: ActivationStatus::Reset,
            activation_started: None,
            object: ObjectStatus::Moving,
            fault: Fault::NONE,
            echo_position: 0,
            last: now,
        }
    }

    pub fn opening_mm(&self) -> f64 {
        self.opening_mm
    }

    /// The output registers as last written.
    pub fn request(&self) -> Request {
        self.request
    }

    /// Integrate the fingers from the last update to `now`.
    pub fn advance(&mut self, now: Instant) {
        let dt = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = now;
        if let (ActivationStatus::InProgress, Some(t0)) = (self.activation, self.activation_started)
        {
            if now.saturating_duration_since(t0) >= self.config.activation_time {
                self.activation = ActivationStatus::Complete;
                self.fault = Fault::NONE;
            }
        }
        if self.activation != ActivationStatus::Complete || !self.request.go_to {
            return;
        }
        self.echo_position = self.request.position;
        if self.object != ObjectStatus::Moving {
            return;
        }
        let target = registers::position_to_mm(self.request.position);
        let step = registers::speed_to_mm_s(self.request.speed) * dt;
        if target < self.opening_mm {
            let mut next = (self.opening_mm - step).max(target);
            if let Some(w) = self.config.object_width_mm {
                // Only an object the fingers are still around can stop them.
                if self.opening_mm >= w - 1e-9 && next < w {
                    next = w;
                    self.object = ObjectStatus::ContactClosing;
                }
            }
            self.opening_mm = next;
        } else {
            self.opening_mm = (self.opening_mm + step).min(target);
        }
        if self.object == ObjectStatus::Moving && (self.opening_mm - target).abs() < 1e-9 {
            self.object = ObjectStatus::AtPosition;
        }
    }

    /// Apply a newly written request at `now` (after advancing to it).
    pub fn write(&mut self, r: Request, now: Instant) {
        self.advance(now);
        let prev = self.request;
        self.request = r;
        if !r.activate {
            // Reset: clears faults and deactivates; the fingers stay where they are.
            self.activation = ActivationStatus::Reset;
            self.activation_started = None;
            self.object = ObjectStatus::Moving;
            self.fault = if r.go_to {
                Fault::NOT_ACTIVATED
            } else {
                Fault::NONE
            };
            return;
        }
        if !prev.activate {
            self.activation = ActivationStatus::InProgress;
            self.activation_started = Some(now);
        }
        if r.go_to && (!prev.go_to || prev.position != r.position || prev.speed != r.speed) {
            self.object = ObjectStatus::Moving;
        }
        if r.go_to && self.activation != ActivationStatus::Complete {
            // Manual: the action waits for the activation to finish.
            self.fault = Fault(0x05);
        }
    }

    /// The input registers at `now`.
    pub fn status(&mut self, now: Instant) -> Status {
        self.advance(now);
        let going = self.request.go_to && self.activation == ActivationStatus::Complete;
        let current = match (going, self.object) {
            (true, ObjectStatus::Moving) => 10,
            // Gripping: current grows with the force request, up to ~600 mA.
            (true, ObjectStatus::ContactClosing | ObjectStatus::ContactOpening) => {
                10 + (u16::from(self.request.force) * 50 / 255) as u8
            }
            _ => 0,
        };
        Status {
            activated: self.request.activate,
            going: self.request.go_to,
            activation: self.activation,
            object: if going {
                self.object
            } else {
                ObjectStatus::Moving
            },
            fault: self.fault,
            controller_fault: 0,
            requested_position: self.echo_position,
            position: registers::mm_to_position(self.opening_mm).unwrap_or(0),
            current,
        }
    }
}

/// What sits behind the register map: the kinematic [`Model`] here, or a physics-backed gripper
/// (rpx-sim's `intera-node` serves the MuJoCo 2F-85 through this trait).
pub trait DeviceModel: Send + 'static {
    /// The output registers were written at `now`.
    fn write(&mut self, r: Request, now: Instant);
    /// The input registers at `now`.
    fn status(&mut self, now: Instant) -> Status;
    /// The output registers as last written.
    fn request(&self) -> Request;
}

impl DeviceModel for Model {
    fn write(&mut self, r: Request, now: Instant) {
        Model::write(self, r, now)
    }
    fn status(&mut self, now: Instant) -> Status {
        Model::status(self, now)
    }
    fn request(&self) -> Request {
        self.request
    }
}

/// The Modbus service: the register map over a shared [`DeviceModel`].
pub struct GripperService<M = Model> {
    slave: u8,
    model: Arc<Mutex<M>>,
}

// Not derived: a derive would require `M: Clone`, but only the Arc is cloned.
impl<M> Clone for GripperService<M> {
    fn clone(&self) -> Self {
        Self {
            slave: self.slave,
            model: self.model.clone(),
        }
    }
}

impl GripperService<Model> {
    pub fn new(config: DeviceConfig) -> Self {
        Self {
            slave: config.slave,
            model: Arc::new(Mutex::new(Model::new(config, Instant::now()))),
        }
    }
}

impl<M: DeviceModel> GripperService<M> {
    /// Serve `model` as Modbus slave `slave`.
    pub fn with_model(slave: u8, model: Arc<Mutex<M>>) -> Self {
        Self { slave, model }
    }

    /// The shared model (to inspect the fingers from outside the server).
    pub fn model(&self) -> Arc<Mutex<M>> {
        self.model.clone()
    }

    fn handle(&self, req: MbRequest<'_>) -> Result<MbResponse, ExceptionCode> {
        let now = Instant::now();
        let mut m = self
            .model
            .lock()
            .map_err(|_| ExceptionCode::ServerDeviceFailure)?;
        let in_block = |base: u16, addr: u16, n: u16| {
            addr >= base
                && n >= 1
                && u32::from(addr) + u32::from(n) <= u32::from(base + REGISTER_COUNT)
        };
        match req {
            MbRequest::ReadInputRegisters(addr, n) => {
                if !in_block(INPUT_REGISTER, addr, n) {
                    return Err(ExceptionCode::IllegalDataAddress);
                }
                let regs = m.status(now).to_registers();
                let i = usize::from(addr - INPUT_REGISTER);
                Ok(MbResponse::ReadInputRegisters(
                    regs[i..i + usize::from(n)].to_vec(),
                ))
            }
            MbRequest::ReadHoldingRegisters(addr, n) => {
                if !in_block(OUTPUT_REGISTER, addr, n) {
                    return Err(ExceptionCode::IllegalDataAddress);
                }
                let regs = m.request().to_registers();
                let i = usize::from(addr - OUTPUT_REGISTER);
                Ok(MbResponse::ReadHoldingRegisters(
                    regs[i..i + usize::from(n)].to_vec(),
                ))
            }
            MbRequest::WriteMultipleRegisters(addr, ref data) => {
                let n = u16::try_from(data.len()).map_err(|_| ExceptionCode::IllegalDataValue)?;
                if !in_block(OUTPUT_REGISTER, addr, n) {
                    return Err(ExceptionCode::IllegalDataAddress);
                }
                let mut regs = m.request().to_registers();
                let i = usize::from(addr - OUTPUT_REGISTER);
                regs[i..i + data.len()].copy_from_slice(data);
                m.write(Request::from_registers(regs), now);
                Ok(MbResponse::WriteMultipleRegisters(addr, n))
            }
            MbRequest::WriteSingleRegister(addr, value) => {
                if !in_block(OUTPUT_REGISTER, addr, 1) {
                    return Err(ExceptionCode::IllegalDataAddress);
                }
                let mut regs = m.request().to_registers();
                regs[usize::from(addr - OUTPUT_REGISTER)] = value;
                m.write(Request::from_registers(regs), now);
                Ok(MbResponse::WriteSingleRegister(addr, value))
            }
            _ => Err(ExceptionCode::IllegalFunction),
        }
    }
}

impl<M: DeviceModel> Service for GripperService<M> {
    type Request = SlaveRequest<'static>;
    type Response = Option<MbResponse>;
    type Exception = ExceptionCode;
    type Future = Ready<Result<Self::Response, Self::Exception>>;

    fn call(&self, req: Self::Request) -> Self::Future {
        // A device on a shared bus stays silent for other slaves.
        if req.slave != self.slave {
            return ready(Ok(None));
        }
        ready(self.handle(req.request).map(Some))
    }
}

/// Serve the simulated gripper on `port` until the port fails. A request that does not decode
/// (noise on the line) restarts the frame reader instead of ending the server.
pub fn serve(port: &str, config: DeviceConfig) -> io::Result<()> {
    let baud = config.baud;
    serve_service(port, baud, GripperService::new(config))
}

/// Serve `service` (any [`DeviceModel`]) on `port` at `baud` until the port fails.
pub fn serve_service<M: DeviceModel>(
    port: &str,
    baud: u32,
    service: GripperService<M>,
) -> io::Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        loop {
            let serial =
                tokio_serial::SerialStream::open(&tokio_serial::new(port, baud)).map_err(|e| {
                    io::Error::other(format!(
                        "cannot open serial port {port} for the simulated gripper: {e}"
                    ))
                })?;
            let server = tokio_modbus::server::rtu::Server::new(serial);
            match server.serve_forever(service.clone()).await {
                Ok(()) => return Ok(()),
                Err(e) if e.kind() == io::ErrorKind::InvalidData => {
                    eprintln!("rpx-robotiq-sim: dropped an undecodable request ({e})");
                }
                Err(e) => return Err(e),
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    fn activated(cfg: DeviceConfig, t0: Instant) -> Model {
        let mut m = Model::new(cfg, t0);
        m.write(Request::activate(), t0);
        assert_eq!(
            m.status(ms(t0, 100)).activation,
            ActivationStatus::InProgress
        );
        assert_eq!(m.status(ms(t0, 300)).activation, ActivationStatus::Complete);
        m
    }

    #[test]
    fn closes_at_the_requested_speed_and_stops_on_the_object() {
        let t0 = Instant::now();
        let mut m = activated(
            DeviceConfig {
                object_width_mm: Some(30.0),
                ..Default::default()
            },
            t0,
        );
        // Full speed is 150 mm/s: 55 mm to the object take ~367 ms.
        let t1 = ms(t0, 300);
        m.write(Request::go_to(255, 255, 255), t1);
        let s = m.status(ms(t0, 400));
        assert_eq!(s.object, ObjectStatus::Moving);
        assert!((m.opening_mm() - 70.0).abs() < 1e-6, "{}", m.opening_mm());
        assert!(s.current > 0);
        let s = m.status(ms(t0, 1000));
        assert_eq!(s.object, ObjectStatus::ContactClosing);
        assert!((s.opening_mm() - 30.0).abs() < 0.4, "{}", s.opening_mm());
        assert_eq!(s.requested_position, 255);
        assert!(
            s.current > 50,
            "gripping current grows with force: {}",
            s.current
        );
    }

    #[test]
    fn opens_at_the_slowest_speed_to_the_open_position() {
        let t0 = Instant::now();
        let mut m = activated(
            DeviceConfig {
                initial_opening_mm: 0.0,
                ..Default::default()
            },
            t0,
        );
        m.write(Request::go_to(0, 0, 0), ms(t0, 300));
        // 20 mm/s for 1 s: 20 mm.
        m.advance(ms(t0, 1300));
        assert!((m.opening_mm() - 20.0).abs() < 1e-6, "{}", m.opening_mm());
        let s = m.status(ms(t0, 5000));
        assert_eq!(s.object, ObjectStatus::AtPosition);
        assert_eq!(s.position, 0);
    }

    #[test]
    fn motion_waits_for_activation_and_reset_clears_everything() {
        let t0 = Instant::now();
        let mut m = Model::new(DeviceConfig::default(), t0);
        // rGTO without rACT: fault 0x07, nothing moves.
        m.write(
            Request {
                go_to: true,
                position: 255,
                ..Request::reset()
            },
            t0,
        );
        let s = m.status(ms(t0, 500));
        assert_eq!(s.fault, Fault::NOT_ACTIVATED);
        assert_eq!(m.opening_mm(), 85.0);
        // Activate and go at once: delayed (0x05) until activation completes, then it moves.
        m.write(Request::go_to(255, 255, 0), ms(t0, 500));
        assert_eq!(m.status(ms(t0, 600)).fault, Fault(0x05));
        let s = m.status(ms(t0, 2000));
        assert_eq!(s.fault, Fault::NONE);
        assert_eq!(s.object, ObjectStatus::AtPosition);
        assert_eq!(s.position, 255);
        m.write(Request::reset(), ms(t0, 2100));
        let s = m.status(ms(t0, 2200));
        assert_eq!(
            (s.activated, s.going, s.activation),
            (false, false, ActivationStatus::Reset)
        );
    }

    #[test]
    fn the_service_checks_addresses_functions_and_slave_id() {
        let svc = GripperService::new(DeviceConfig::default());
        assert_eq!(
            svc.handle(MbRequest::ReadInputRegisters(INPUT_REGISTER + 1, 3))
                .err(),
            Some(ExceptionCode::IllegalDataAddress)
        );
        assert_eq!(
            svc.handle(MbRequest::ReadCoils(0, 1)).err(),
            Some(ExceptionCode::IllegalFunction)
        );
        let w = svc.handle(MbRequest::WriteMultipleRegisters(
            OUTPUT_REGISTER,
            vec![0x0900, 0x00FF, 0xFFFF].into(),
        ));
        assert_eq!(
            w.ok(),
            Some(MbResponse::WriteMultipleRegisters(OUTPUT_REGISTER, 3))
        );
        let r = svc.handle(MbRequest::ReadHoldingRegisters(OUTPUT_REGISTER, 3));
        assert_eq!(
            r.ok(),
            Some(MbResponse::ReadHoldingRegisters(vec![
                0x0900, 0x00FF, 0xFFFF
            ]))
        );
        // Single-register write of the force/speed register only.
        let w = svc.handle(MbRequest::WriteSingleRegister(OUTPUT_REGISTER + 2, 0x1020));
        assert_eq!(
            w.ok(),
            Some(MbResponse::WriteSingleRegister(OUTPUT_REGISTER + 2, 0x1020))
        );
        let r = svc.handle(MbRequest::ReadHoldingRegisters(OUTPUT_REGISTER + 2, 1));
        assert_eq!(r.ok(), Some(MbResponse::ReadHoldingRegisters(vec![0x1020])));
        let other = SlaveRequest {
            slave: 3,
            request: MbRequest::ReadInputRegisters(INPUT_REGISTER, 3),
        };
        assert_eq!(svc.call(other).into_inner(), Ok(None));
    }
}
