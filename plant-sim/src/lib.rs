//! The plant simulator as an [`IoHandler`]: it answers the daemon exactly as a DAQ driver
//! would, with a simulated stage behind it. Each actuation advances the plant by exactly
//! one sample period with the output held (zero-order hold), so lockstep runs are
//! deterministic and independent of wall-clock time.
#![deny(missing_docs)]

pub mod app;
mod config;

pub use config::{ConfigError, SimConfig, DEFAULT_SIM_CONFIG};

use hil_control::spec::PlantSpec;
use hil_control::Plant;
use hil_exchange::IoHandler;
use shm_schema::*;

/// The simulator state between experiments and during one.
pub struct Simulator {
    config: SimConfig,
    plant: Option<Box<dyn Plant>>,
    source: String,
    next_actuation: u64,
    actuations: u64,
    faults: u64,
    applied: f64,
    sticky_status: u32,
    skipped_periods: u64,
    pre_answered: Option<u64>,
}

/// Most periods one request catches up on (10 s at 100 kHz): beyond that the daemon has
/// been gone for long, and the plant resumes from where it is.
const MAX_CATCH_UP: u64 = 1_000_000;

impl Simulator {
    /// A simulator for `config`. The plant is built when an experiment begins, for the
    /// experiment's sample period.
    pub fn new(config: SimConfig) -> Self {
        let source = format!("plant-sim:{}", plant_name(&config.plant));
        let applied = config.io.safe_output;
        Self {
            config,
            plant: None,
            source,
            next_actuation: 0,
            actuations: 0,
            faults: 0,
            applied,
            sticky_status: STATUS_OUTPUTS_SAFE,
            skipped_periods: 0,
            pre_answered: None,
        }
    }

    /// Faults counted since start.
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// Periods the plant advanced on its own because the daemon skipped their cycles.
    pub fn skipped_periods(&self) -> u64 {
        self.skipped_periods
    }

    fn answer(&mut self, kind: u32, seq: u64, now_ns: u64) -> Uplink {
        let mut up = Uplink::new(kind, Header::new(seq, now_ns, now_ns));
        up.status = self.sticky_status;
        self.sticky_status &= STATUS_OUTPUTS_SAFE;
        up.actuations = self.actuations;
        up.faults = self.faults;
        up.set_outputs_applied(&[self.applied]);
        up.source = [0; 32];
        let n = self.source.len().min(32);
        up.source[..n].copy_from_slice(&self.source.as_bytes()[..n]);
        up
    }

    fn sample(&mut self, seq: u64, now_ns: u64) -> Uplink {
        let mut up = self.answer(UPLINK_SAMPLE, seq, now_ns);
        if let Some(p) = self.plant.as_mut() {
            let y = p.measure();
            // Channel 1: the true plant velocity, for controllers configured to use it
            // instead of estimating it (simulation only).
            match p.true_velocity() {
                Some(v) => up.set_inputs(&[y, v]),
                None => up.set_inputs(&[y]),
            }
        }
        up
    }

    fn begin(&mut self, frame: &Downlink, now_ns: u64) -> Uplink {
        self.pre_answered = None;
        let ts = frame.period_ns as f64 * 1e-9;
        let mut spec = self.config.plant.clone();
        if frame.seed != 0 {
            spec.set_seed(frame.seed);
        }
        self.actuations = 0;
        self.next_actuation = 0;
        self.applied = self.config.io.safe_output;
        self.sticky_status = STATUS_OUTPUTS_SAFE;
        match spec.build(ts) {
            Ok(plant) => {
                self.plant = Some(plant);
                let mut up = self.answer(UPLINK_READY, frame.header.seq, now_ns);
                let (input_unit, output_unit) = units(&self.config.plant);
                let y = ChannelInfo::new(ROLE_POSITION, output_unit, "y");
                let drive = ChannelInfo::new(ROLE_DRIVE, input_unit, "u");
                // Same shape as every SAMPLE that follows: the READY is the declaration.
                let p = self.plant.as_mut().expect("just built");
                let y0 = p.measure();
                match p.true_velocity() {
                    Some(v) => {
                        let vel =
                            ChannelInfo::new(ROLE_VELOCITY, velocity_unit(output_unit), "v_true");
                        up.set_inputs(&[y0, v]);
                        up.declare(&[y, vel], &[drive]);
                    }
                    None => {
                        up.set_inputs(&[y0]);
                        up.declare(&[y], &[drive]);
                    }
                }
                up
            }
            Err(_) => {
                self.plant = None;
                self.faults += 1;
                let mut up = self.answer(UPLINK_STATUS, frame.header.seq, now_ns);
                up.status |= STATUS_DEVICE_FAULT;
                up
            }
        }
    }
}

impl IoHandler for Simulator {
    fn handle(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink> {
        match frame.kind {
            DOWNLINK_BEGIN => Some(self.begin(frame, now_ns)),
            DOWNLINK_SAMPLE => {
                let seq = frame.header.seq;
                if self.plant.is_none() {
                    self.faults += 1;
                    let mut up = self.answer(UPLINK_STATUS, seq, now_ns);
                    up.status |= STATUS_DEVICE_FAULT;
                    return Some(up);
                }
                if seq != self.next_actuation {
                    self.sticky_status |= STATUS_SEQUENCE_GAP;
                }
                if seq > self.next_actuation {
                    // The daemon skipped cycles (overruns): a real stage kept moving with
                    // the output held meanwhile, so the simulated one does too, and a
                    // realtime run's physics follows the wall clock.
                    let behind = (seq - self.next_actuation).min(MAX_CATCH_UP);
                    if let Some(p) = self.plant.as_mut() {
                        for _ in 0..behind {
                            p.step(self.applied);
                        }
                    }
                    self.skipped_periods += behind;
                    self.next_actuation = seq;
                }
                if self.pre_answered == Some(seq) {
                    // Answered when its actuation arrived (lockstep).
                    self.pre_answered = None;
                    return None;
                }
                Some(self.sample(seq, now_ns))
            }
            DOWNLINK_ACTUATE => {
                let requested = frame.outputs().first().copied().unwrap_or(self.applied);
                let io = &self.config.io;
                let u = requested.clamp(io.output_min, io.output_max);
                if u != requested {
                    self.sticky_status |= STATUS_OUTPUT_CLAMPED;
                }
                self.sticky_status &= !STATUS_OUTPUTS_SAFE;
                self.applied = u;
                if let Some(p) = self.plant.as_mut() {
                    p.step(u);
                }
                self.actuations += 1;
                self.next_actuation = frame.header.seq + 1;
                // Lockstep (no deadline): virtual time makes the next sample the plant's
                // state right after this step, whenever it is asked for, so it is sent
                // now and the request that follows is not answered twice. The daemon's
                // request and this answer cross instead of queueing behind each other.
                if frame.header.t_ref_ns == 0 && self.plant.is_some() {
                    let next = self.next_actuation;
                    self.pre_answered = Some(next);
                    return Some(self.sample(next, now_ns));
                }
                None
            }
            DOWNLINK_SAFE => {
                // Simulated time only advances with actuations, so the plant just holds.
                self.applied = self.config.io.safe_output;
                self.sticky_status |= STATUS_OUTPUTS_SAFE;
                Some(self.answer(UPLINK_STATUS, frame.header.seq, now_ns))
            }
            _ => None,
        }
    }

    fn refused(&mut self, frame: &Downlink, now_ns: u64) -> Option<Uplink> {
        self.faults += 1;
        let mut up = self.answer(UPLINK_STATUS, frame.header.seq, now_ns);
        up.status |= STATUS_FRAME_REFUSED;
        Some(up)
    }
}

// Through the spec's serde form, so new plant kinds in hil-control need no change here.
/// The plant's input and output units: the papers' models are written in their own
/// (Chen's bimorph in SI, Hwang's P-246 from µm to µm).
fn units(spec: &PlantSpec) -> (u8, u8) {
    match spec {
        PlantSpec::NanoOp65(_) | PlantSpec::LinearTf(_) => (UNIT_VOLT, UNIT_MICROMETRE),
        PlantSpec::Bimorph(_) => (UNIT_VOLT, UNIT_METRE),
        PlantSpec::P246(_) => (UNIT_MICROMETRE, UNIT_MICROMETRE),
    }
}

fn velocity_unit(position_unit: u8) -> u8 {
    if position_unit == UNIT_METRE {
        UNIT_METRE_PER_S
    } else {
        UNIT_MICROMETRE_PER_S
    }
}

fn plant_name(spec: &PlantSpec) -> String {
    toml::Value::try_from(spec)
        .ok()
        .and_then(|v| v.get("kind").and_then(|k| k.as_str()).map(str::to_owned))
        .unwrap_or_else(|| "plant".to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim() -> Simulator {
        Simulator::new(SimConfig::parse(DEFAULT_SIM_CONFIG, "test").unwrap())
    }

    fn begin(s: &mut Simulator) {
        let mut b = Downlink::new(DOWNLINK_BEGIN, Header::new(1, 0, 0), &[0.0]);
        b.period_ns = 100_000;
        assert_eq!(s.handle(&b, 0).unwrap().kind, UPLINK_READY);
    }

    fn y_after(s: &mut Simulator, seq: u64, deadline: u64) -> f64 {
        let req = Downlink::new(DOWNLINK_SAMPLE, Header::new(seq, 0, deadline), &[]);
        s.handle(&req, 0).unwrap().inputs[0]
    }

    fn actuate(s: &mut Simulator, seq: u64, u: f64, deadline: u64) -> Option<Uplink> {
        s.handle(
            &Downlink::new(DOWNLINK_ACTUATE, Header::new(seq, 0, deadline), &[u]),
            0,
        )
    }

    #[test]
    fn skipped_cycles_advance_the_plant_with_the_output_held() {
        // Realtime (frames carry deadlines): cycles 1..4 skipped by the daemon.
        let mut a = sim();
        begin(&mut a);
        y_after(&mut a, 0, 1);
        assert!(actuate(&mut a, 0, 20.0, 1).is_none());
        let y_skip = y_after(&mut a, 5, 1);
        assert_eq!(a.skipped_periods(), 4);
        // The same plant driven every cycle with 20 V held.
        let mut b = sim();
        begin(&mut b);
        y_after(&mut b, 0, 1);
        actuate(&mut b, 0, 20.0, 1);
        for k in 1..5 {
            y_after(&mut b, k, 1);
            actuate(&mut b, k, 20.0, 1);
        }
        let y_every = y_after(&mut b, 5, 1);
        assert_eq!(y_skip.to_bits(), y_every.to_bits());
        assert!(y_skip > 0.0);
    }

    #[test]
    fn lockstep_answers_the_next_sample_with_the_actuation_once() {
        let mut s = sim();
        begin(&mut s);
        y_after(&mut s, 0, 0);
        let next = actuate(&mut s, 0, 20.0, 0).expect("the next sample comes at once");
        assert_eq!((next.kind, next.header.seq), (UPLINK_SAMPLE, 1));
        let req = Downlink::new(DOWNLINK_SAMPLE, Header::new(1, 0, 0), &[]);
        assert!(s.handle(&req, 0).is_none(), "not answered twice");
        // A request the actuation did not answer is answered as usual.
        let req = Downlink::new(DOWNLINK_SAMPLE, Header::new(1, 0, 0), &[]);
        assert!(s.handle(&req, 0).is_some());
    }

    fn ready_of(plant: &str) -> Uplink {
        let start = DEFAULT_SIM_CONFIG.find("[plant]").unwrap();
        let end = start + DEFAULT_SIM_CONFIG[start + 1..].find("\n[").unwrap() + 1;
        let text = format!(
            "{}[plant]\n{plant}\n{}",
            &DEFAULT_SIM_CONFIG[..start],
            &DEFAULT_SIM_CONFIG[end..]
        );
        let mut s = Simulator::new(SimConfig::parse(&text, "test").unwrap());
        let mut b = Downlink::new(DOWNLINK_BEGIN, Header::new(1, 0, 0), &[0.0]);
        b.period_ns = 100_000;
        s.handle(&b, 0).unwrap()
    }

    #[test]
    fn ready_declares_the_channels_every_sample_carries_in_the_plants_units() {
        let up = ready_of("kind = \"nano-op65\"");
        let map = up.channel_map().unwrap();
        assert_eq!(map.position_info().unit_symbol(), "µm");
        assert_eq!(map.drive_info().unit_symbol(), "V");
        let mut s = sim();
        begin(&mut s);
        let sample = s
            .handle(
                &Downlink::new(DOWNLINK_SAMPLE, Header::new(0, 0, 0), &[]),
                0,
            )
            .unwrap();
        assert_eq!(sample.n_inputs as usize, map.n_inputs);
        if let Some(v) = map.velocity {
            assert_eq!(map.inputs[v].unit_symbol(), "µm/s");
        }
        let bimorph = ready_of("kind = \"bimorph\"").channel_map().unwrap();
        assert_eq!(bimorph.position_info().unit_symbol(), "m");
        assert_eq!(
            bimorph.inputs[bimorph.velocity.unwrap()].unit_symbol(),
            "m/s"
        );
    }
}
