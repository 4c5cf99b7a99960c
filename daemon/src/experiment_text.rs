//! Experiment files written by programs (the benchmark, the cross-process tests): the
//! papers' loop, Edardar's PI + feedforward with the nominal Nano-OP65 inverse tracking a
//! sine, with the keys a caller varies. One writer, so every such file is one the parser
//! accepts and the format changes in one place.
use std::fmt::Write;

/// A PI + feedforward experiment on a sine reference, as experiment-file text.
#[derive(Clone, Debug, PartialEq)]
pub struct PiFfSine {
    name: String,
    mode: String,
    rate_hz: f64,
    duration_s: f64,
    kp: f64,
    ki: f64,
    g: f64,
    amplitude: f64,
    frequency: f64,
    output: [f64; 2],
    safe_output: Option<f64>,
    settings: Vec<String>,
    evaluation: Vec<String>,
    signals: Vec<String>,
}

impl PiFfSine {
    /// Table 3.1's loop (kp = 3, ki = 50, g = 1) on a 25 µm, 10 Hz sine, outputs in
    /// [−20, 150] V; `mode` is `realtime` or `lockstep`.
    pub fn new(name: &str, mode: &str, rate_hz: f64, duration_s: f64) -> Self {
        Self {
            name: name.to_owned(),
            mode: mode.to_owned(),
            rate_hz,
            duration_s,
            kp: 3.0,
            ki: 50.0,
            g: 1.0,
            amplitude: 25.0,
            frequency: 10.0,
            output: [-20.0, 150.0],
            safe_output: None,
            settings: Vec::new(),
            evaluation: Vec::new(),
            signals: Vec::new(),
        }
    }

    /// The proportional gain. kp = 3 needs more than ~46.5 kHz to be stable; slower loops
    /// use 0 (integral action and feedforward only).
    pub fn kp(mut self, kp: f64) -> Self {
        self.kp = kp;
        self
    }

    /// The reference's frequency, Hz.
    pub fn frequency(mut self, hz: f64) -> Self {
        self.frequency = hz;
        self
    }

    /// `[limits] output_min` and `output_max`.
    pub fn output_range(mut self, min: f64, max: f64) -> Self {
        self.output = [min, max];
        self
    }

    /// `[limits] safe_output`.
    pub fn safe_output(mut self, safe: f64) -> Self {
        self.safe_output = Some(safe);
        self
    }

    /// A top-level key as a TOML line, e.g. `on_missed_sample = "hold"`; several lines may
    /// come in one string.
    pub fn set(mut self, line: impl Into<String>) -> Self {
        self.settings.push(line.into());
        self
    }

    /// A line of the `[evaluation]` table, e.g. `last_periods = 2.0`.
    pub fn evaluate(mut self, line: impl Into<String>) -> Self {
        self.evaluation.push(line.into());
        self
    }

    /// `[recording] signals`: extra values recorded every cycle into signals.npy.
    pub fn signals(mut self, names: &[&str]) -> Self {
        self.signals = names.iter().map(|n| (*n).to_owned()).collect();
        self
    }

    /// The file's text.
    pub fn text(&self) -> String {
        let mut t = String::new();
        // Writing into a String cannot fail.
        let _ = writeln!(t, "name = {:?}", self.name);
        let _ = writeln!(t, "mode = {:?}", self.mode);
        let _ = writeln!(t, "rate_hz = {:?}", self.rate_hz);
        let _ = writeln!(t, "duration_s = {:?}", self.duration_s);
        for line in &self.settings {
            let _ = writeln!(t, "{line}");
        }
        if !self.signals.is_empty() {
            let _ = writeln!(t, "[recording]\nsignals = {:?}", self.signals);
        }
        if !self.evaluation.is_empty() {
            let _ = writeln!(t, "[evaluation]");
            for line in &self.evaluation {
                let _ = writeln!(t, "{line}");
            }
        }
        let _ = writeln!(t, "[limits]");
        if let Some(s) = self.safe_output {
            let _ = writeln!(t, "safe_output = {s:?}");
        }
        let _ = writeln!(t, "output_min = {:?}", self.output[0]);
        let _ = writeln!(t, "output_max = {:?}", self.output[1]);
        let _ = writeln!(t, "[reference]\nkind = \"sine\"");
        let _ = writeln!(t, "amplitude = {:?}", self.amplitude);
        let _ = writeln!(t, "frequency = {:?}", self.frequency);
        let _ = writeln!(t, "[controller]\nkind = \"pi-ff\"");
        let _ = writeln!(
            t,
            "kp = {:?}\nki = {:?}\ng = {:?}",
            self.kp, self.ki, self.g
        );
        let _ = writeln!(t, "inverse = \"nano-op65\"");
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::{Experiment, Mode};

    #[test]
    fn the_text_is_an_experiment_the_parser_accepts_with_every_setting() {
        let text = PiFfSine::new("t", "realtime", 20_000.0, 1.5)
            .kp(0.0)
            .frequency(100.0)
            .output_range(-10.0, 10.0)
            .safe_output(0.5)
            .set("on_missed_sample = \"hold\"\npeer_lost_after = 7")
            .evaluate("last_periods = 2.0")
            .text();
        let e = Experiment::parse(&text, "t").unwrap();
        let f = &e.file;
        assert_eq!(
            (f.mode, f.rate_hz, f.duration_s),
            (Mode::Realtime, 20_000.0, 1.5)
        );
        assert_eq!(f.peer_lost_after, 7);
        assert_eq!(f.limits.safe_output, 0.5);
        assert_eq!((f.limits.output_min, f.limits.output_max), (-10.0, 10.0));
        assert!(text.contains("kp = 0.0") && text.contains("frequency = 100.0"));
        assert!(e.prepare().is_ok());
    }
}
