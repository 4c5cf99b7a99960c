//! What the firmware does, with a simulated stage behind its converters: the reference
//! implementation of the board side of `docs/serial-protocol.md`.
//!
//! Time on the emulated board advances like plant-sim's: one sample period per APPLY
//! exchange, the output held in between (zero-order hold). So a run through the serial
//! chain is the same discrete system as a run against plant-sim, and the two can be
//! compared sample by sample.
use hil_control::spec::PlantSpec;
use hil_control::Plant;
use serde::Deserialize;

use crate::protocol::*;

/// The emulated board's electrical side.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BoardSpec {
    /// DAC outputs on the board.
    #[serde(default = "one")]
    pub outputs: usize,
    /// ADC inputs on the board.
    #[serde(default = "one")]
    pub inputs: usize,
    /// DAC range, V at the connector; requests outside are clamped.
    #[serde(default = "dac_range")]
    pub dac_range_v: [f64; 2],
    /// ADC range, V; a reading outside is reported invalid (out of range).
    #[serde(default = "adc_range")]
    pub adc_range_v: [f64; 2],
    /// Gain of the (emulated) piezo amplifier: plant input units per DAC volt.
    #[serde(default = "amp_gain")]
    pub amplifier_gain: f64,
    /// Sensor sensitivity, V per µm of plant output.
    #[serde(default = "sensor_gain")]
    pub sensor_v_per_um: f64,
    /// Sensor voltage at zero displacement, V.
    #[serde(default)]
    pub sensor_offset_v: f64,
}

fn one() -> usize {
    1
}
fn dac_range() -> [f64; 2] {
    [-10.0, 10.0]
}
fn adc_range() -> [f64; 2] {
    [-10.0, 10.0]
}
fn amp_gain() -> f64 {
    1.0
}
fn sensor_gain() -> f64 {
    0.1
}

impl Default for BoardSpec {
    fn default() -> Self {
        Self {
            outputs: 1,
            inputs: 1,
            dac_range_v: dac_range(),
            adc_range_v: adc_range(),
            amplifier_gain: amp_gain(),
            sensor_v_per_um: sensor_gain(),
            sensor_offset_v: 0.0,
        }
    }
}

/// The board's state.
pub struct Board {
    spec: BoardSpec,
    plant_spec: PlantSpec,
    plant: Option<Box<dyn Plant>>,
    safe_uv: [i32; MAX_WIRE_CHANNELS],
    applied_uv: [i32; MAX_WIRE_CHANNELS],
    outputs_safe: bool,
    cycle: u32,
    watchdog_ns: u64,
    last_command_ns: u64,
    pending: u16,
    /// Frames refused since start.
    pub rx_errors: u64,
    /// Watchdog trips since start.
    pub watchdog_trips: u64,
}

/// Why the applied outputs changed, for the emulator's log.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Change {
    /// CONFIGURE: outputs at the safe values.
    Configured,
    /// An APPLY exchange.
    Applied,
    /// A SAFE command.
    SafeCommand,
    /// The board's watchdog.
    Watchdog,
}

impl Board {
    /// A board in its power-on state: not configured, outputs at 0 V.
    pub fn new(spec: BoardSpec, plant: PlantSpec) -> Self {
        Self {
            spec,
            plant_spec: plant,
            plant: None,
            safe_uv: [0; MAX_WIRE_CHANNELS],
            applied_uv: [0; MAX_WIRE_CHANNELS],
            outputs_safe: true,
            cycle: 0,
            watchdog_ns: 0,
            last_command_ns: 0,
            pending: 0,
            rx_errors: 0,
            watchdog_trips: 0,
        }
    }

    /// The outputs on the DACs, µV.
    pub fn applied(&self) -> &[i32] {
        &self.applied_uv[..self.spec.outputs]
    }

    /// Whether the outputs are at their safe values.
    pub fn outputs_safe(&self) -> bool {
        self.outputs_safe
    }

    /// The board's cycle counter.
    pub fn cycle(&self) -> u32 {
        self.cycle
    }

    /// A frame could not be decoded: reported in the next reply.
    pub fn rx_error(&mut self) {
        self.rx_errors += 1;
        self.pending |= BOARD_RX_ERROR;
    }

    /// When the watchdog would fire, if it is armed (outputs live), ns.
    pub fn watchdog_due(&self) -> Option<u64> {
        (self.watchdog_ns != 0 && !self.outputs_safe)
            .then_some(self.last_command_ns + self.watchdog_ns)
    }

    /// Runs the watchdog at `now_ns`; returns whether it drove the outputs safe.
    pub fn tick(&mut self, now_ns: u64) -> bool {
        match self.watchdog_due() {
            Some(due) if now_ns >= due => {
                self.go_safe();
                self.watchdog_trips += 1;
                self.pending |= BOARD_WATCHDOG;
                true
            }
            _ => false,
        }
    }

    fn go_safe(&mut self) {
        self.applied_uv = self.safe_uv;
        self.outputs_safe = true;
    }

    /// Executes one command at `now_ns`; returns the reply and what changed.
    pub fn handle(&mut self, cmd: &Command, now_ns: u64) -> (Reply, Option<Change>) {
        self.last_command_ns = now_ns;
        let mut r = Reply::to(cmd);
        r.status = core::mem::take(&mut self.pending);
        let mut change = None;
        let fits = cmd.n_out as usize == self.spec.outputs && cmd.n_in as usize == self.spec.inputs;
        if !fits {
            r.status |= BOARD_REFUSED;
        } else {
            match cmd.kind {
                CMD_CONFIGURE => match self.configure(cmd) {
                    Ok(()) => change = Some(Change::Configured),
                    Err(()) => r.status |= BOARD_REFUSED,
                },
                _ if self.plant.is_none() => r.status |= BOARD_NOT_CONFIGURED,
                CMD_SAFE => {
                    if !self.outputs_safe {
                        change = Some(Change::SafeCommand);
                    }
                    self.go_safe();
                }
                CMD_EXCHANGE if cmd.flags & FLAG_APPLY != 0 => {
                    for i in 0..self.spec.outputs {
                        let v = cmd.outputs[i];
                        let lo = volts_to_uv(self.spec.dac_range_v[0]);
                        let hi = volts_to_uv(self.spec.dac_range_v[1]);
                        if v < lo || v > hi {
                            r.status |= BOARD_OUTPUT_CLAMPED;
                        }
                        self.applied_uv[i] = v.clamp(lo, hi);
                    }
                    self.outputs_safe = self.applied_uv == self.safe_uv;
                    change = Some(Change::Applied);
                }
                _ => {}
            }
        }
        r.n_out = self.spec.outputs as u8;
        r.n_in = self.spec.inputs as u8;
        r.outputs = self.applied_uv;
        if self.plant.is_some() {
            // Sensor noise is drawn once per sample-only exchange (and none for the other
            // commands), exactly as often as plant-sim draws it, so a seeded noisy plant
            // gives the same sequence through the serial chain.
            let fresh = cmd.kind == CMD_EXCHANGE && cmd.flags & FLAG_APPLY == 0;
            r.status |= self.sample(&mut r.inputs, fresh);
        }
        if self.outputs_safe {
            r.status |= BOARD_OUTPUTS_SAFE;
        }
        if self.plant.is_none() {
            r.status |= BOARD_NOT_CONFIGURED;
        }
        // The reply reports the inputs sampled right after the outputs were written; the
        // stage then moves under the new outputs for one period.
        if change == Some(Change::Applied) {
            let u = self.applied_uv[0] as f64 * 1e-6 * self.spec.amplifier_gain;
            if let Some(p) = self.plant.as_mut() {
                p.step(u);
            }
            self.cycle = self.cycle.wrapping_add(1);
        }
        r.cycle = self.cycle;
        (r, change)
    }

    fn sample(&mut self, inputs: &mut [i32; MAX_WIRE_CHANNELS], fresh: bool) -> u16 {
        let y = match self.plant.as_mut() {
            Some(p) if fresh => p.measure(),
            Some(p) => p.true_output(),
            None => 0.0,
        };
        let v = y * self.spec.sensor_v_per_um + self.spec.sensor_offset_v;
        let [lo, hi] = self.spec.adc_range_v;
        let mut status = 0;
        // One sensor; further inputs read the same signal (a loopback of channel 0).
        for d in inputs.iter_mut().take(self.spec.inputs) {
            if (lo..=hi).contains(&v) {
                *d = volts_to_uv(v);
            } else {
                *d = SAMPLE_INVALID;
                status |= BOARD_INPUT_OOR;
            }
        }
        status
    }

    fn configure(&mut self, cmd: &Command) -> Result<(), ()> {
        if cmd.period_ns == 0 {
            return Err(());
        }
        let mut spec = self.plant_spec.clone();
        if cmd.seed != 0 {
            spec.set_seed(cmd.seed);
        }
        self.plant = Some(spec.build(cmd.period_ns as f64 * 1e-9).map_err(|_| ())?);
        self.safe_uv = cmd.outputs;
        self.watchdog_ns = cmd.watchdog_ms as u64 * 1_000_000;
        self.cycle = 0;
        self.go_safe();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn board() -> Board {
        let plant: PlantSpec = toml::from_str::<toml::Table>(
            "kind = \"nano-op65\"\nweight_perturbation = 0.15\nconvention = \"full-width\"\n",
        )
        .unwrap()
        .try_into()
        .unwrap();
        Board::new(BoardSpec::default(), plant)
    }

    fn configure(b: &mut Board) {
        let mut c = Command::new(CMD_CONFIGURE, 1, 1, 1);
        c.period_ns = 1_000_000;
        c.watchdog_ms = 5;
        c.outputs[0] = 250_000;
        let (r, ch) = b.handle(&c, 0);
        assert_eq!(ch, Some(Change::Configured));
        assert_eq!(
            r.status & (BOARD_REFUSED | BOARD_NOT_CONFIGURED),
            0,
            "{r:?}"
        );
    }

    #[test]
    fn commands_before_configure_are_refused_and_outputs_stay_safe() {
        let mut b = board();
        let mut c = Command::new(CMD_EXCHANGE, 1, 1, 1);
        c.flags = FLAG_APPLY;
        c.outputs[0] = 3_000_000;
        let (r, ch) = b.handle(&c, 0);
        assert_ne!(r.status & BOARD_NOT_CONFIGURED, 0);
        assert_eq!(ch, None);
        assert!(b.outputs_safe());
    }

    #[test]
    fn apply_clamps_steps_and_the_watchdog_makes_safe() {
        let mut b = board();
        configure(&mut b);
        assert_eq!(b.applied(), &[250_000]);
        let mut c = Command::new(CMD_EXCHANGE, 2, 1, 1);
        c.flags = FLAG_APPLY;
        c.outputs[0] = 12_000_000;
        let mut y = 0;
        for k in 0..50 {
            let (r, _) = b.handle(&c, k * 1_000_000);
            assert_ne!(r.status & BOARD_OUTPUT_CLAMPED, 0);
            y = r.inputs[0];
        }
        assert_eq!(b.applied(), &[10_000_000]);
        // 10 V: near full stroke (~95 um), inside the ADC at 0.1 V/um.
        assert!(y > 5_000_000 && y < 10_000_000, "sensor {y} uV");
        assert_eq!(b.cycle(), 50);
        assert!(!b.tick(49_000_000 + 4_000_000));
        assert!(b.tick(49_000_000 + 5_000_001));
        assert_eq!(b.applied(), &[250_000]);
        let (r, _) = b.handle(&Command::new(CMD_SAFE, 3, 1, 1), 60_000_000);
        assert_ne!(r.status & BOARD_WATCHDOG, 0, "the trip is reported once");
        let (r, _) = b.handle(&Command::new(CMD_SAFE, 4, 1, 1), 61_000_000);
        assert_eq!(r.status & BOARD_WATCHDOG, 0);
        assert_ne!(r.status & BOARD_OUTPUTS_SAFE, 0);
    }
}
