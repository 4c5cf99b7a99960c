//! Changing a running experiment's numbers: the controller's named gains and the
//! reference's amplitude, frequency and offset.
//!
//! The control thread checks a change as the experiment file's value would be checked
//! ([`Knobs::check`]) and puts it in a preallocated wait-free [`Mailbox`]; the cycle takes
//! it at a cycle boundary ([`Inbox::apply`]: no lock, no allocation), applies it (the
//! controller re-seeds its integrator so the command does not jump), flags that cycle's
//! telemetry record and logs `k`, old and new value. A change names the cycle it is for,
//! so a lockstep run with changes is reproduced by giving the same changes again
//! (`[[tuning]]` in the experiment file, which is what the manifest lists).
use hil_control::reference::Reference;
use hil_control::tuning::Tunable;
use hil_control::Controller;
use serde::{Deserialize, Serialize};

use crate::experiment::{Experiment, MAX_NUMBER, MAX_SIGNAL};

/// Changes a run accepts; a further one is refused, so the log never overflows.
pub const MAX_CHANGES: usize = 256;
/// Changes waiting for their cycle at once.
const MAILBOX: usize = 64;
/// Longest name of a changeable number, bytes.
const NAME_BYTES: usize = 40;
/// Longest "who", bytes (longer is cut at a character boundary).
const WHO_BYTES: usize = 64;

/// What a change is of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// The controller's tunable of this index.
    Controller(usize),
    /// The reference's tunable of this index.
    Reference(usize),
}

/// A short text that crosses the ring by copy (a `String` would allocate or free there).
#[derive(Clone, Copy)]
pub struct Label<const N: usize> {
    len: usize,
    bytes: [u8; N],
}

impl<const N: usize> Label<N> {
    /// `text`, cut at the last character boundary that fits.
    pub fn new(text: &str) -> Self {
        let mut len = text.len().min(N);
        while !text.is_char_boundary(len) {
            len -= 1;
        }
        let mut bytes = [0; N];
        bytes[..len].copy_from_slice(&text.as_bytes()[..len]);
        Self { len, bytes }
    }

    /// The text.
    pub fn as_str(&self) -> &str {
        // Built from a &str cut at a character boundary.
        std::str::from_utf8(&self.bytes[..self.len]).unwrap_or("")
    }
}

impl<const N: usize> std::fmt::Debug for Label<N> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.as_str().fmt(f)
    }
}

/// One checked change on its way to the cycle.
#[derive(Clone, Copy, Debug)]
pub struct Change {
    /// Its number in this run, from 1.
    pub id: u64,
    /// What it changes.
    pub target: Target,
    /// The new value, checked.
    pub value: f64,
    /// The cycle it is for: taken at the first cycle boundary at or after it.
    pub at_cycle: u64,
    /// The number's name (`kp`, `reference.frequency`).
    pub name: Label<NAME_BYTES>,
    /// Who asked (`hil set`, `console 127.0.0.1`, `experiment file`).
    pub who: Label<WHO_BYTES>,
}

/// A change as the cycle applied it.
#[derive(Clone, Copy, Debug)]
pub struct Applied {
    /// The change.
    pub change: Change,
    /// The cycle whose controller step first used the new value.
    pub k: u64,
    /// The value before.
    pub old: f64,
}

/// A change as the summary and the manifest list it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChangeRecord {
    /// The cycle it took effect at.
    pub k: u64,
    /// What changed.
    pub name: String,
    /// The value before.
    pub old: f64,
    /// The value after.
    pub new: f64,
    /// Who asked.
    pub who: String,
    /// The cycle asked for, when it was not simply the next one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_cycle: Option<u64>,
}

impl From<&Applied> for ChangeRecord {
    fn from(a: &Applied) -> Self {
        Self {
            k: a.k,
            name: a.change.name.as_str().to_owned(),
            old: a.old,
            new: a.change.value,
            who: a.change.who.as_str().to_owned(),
            at_cycle: (a.change.at_cycle != 0).then_some(a.change.at_cycle),
        }
    }
}

/// The control thread's end: changes in, applied changes back.
pub struct Mailbox {
    tx: rtrb::Producer<Change>,
    rx: rtrb::Consumer<Applied>,
    sent: u64,
}

/// The cycle's end, inside the prepared run.
pub struct Inbox {
    rx: rtrb::Consumer<Change>,
    tx: rtrb::Producer<Applied>,
    /// Changes taken out of the ring whose cycle has not come; preallocated for
    /// [`MAILBOX`], so one for a later cycle never holds back one for the next.
    waiting: Vec<Change>,
    /// Every change applied this run, in order; preallocated for [`MAX_CHANGES`].
    log: Vec<Applied>,
}

/// A mailbox and its inbox, allocated here, once per run.
pub fn mailbox() -> (Mailbox, Inbox) {
    let (tx, rx) = rtrb::RingBuffer::new(MAILBOX);
    let (back_tx, back_rx) = rtrb::RingBuffer::new(MAX_CHANGES);
    (
        Mailbox {
            tx,
            rx: back_rx,
            sent: 0,
        },
        Inbox {
            rx,
            tx: back_tx,
            waiting: Vec::with_capacity(MAILBOX),
            log: Vec::with_capacity(MAX_CHANGES),
        },
    )
}

impl Mailbox {
    /// Queues `change` (its id is set here); refused when the run has taken
    /// [`MAX_CHANGES`] or the mailbox is full of changes for later cycles.
    pub fn send(&mut self, mut change: Change) -> Result<u64, String> {
        if self.sent as usize >= MAX_CHANGES {
            return Err(format!(
                "this run has taken its {MAX_CHANGES} changes; start another run for more"
            ));
        }
        change.id = self.sent + 1;
        self.tx.push(change).map_err(|_| {
            format!("{MAILBOX} changes are waiting for their cycles; wait for them first")
        })?;
        self.sent += 1;
        Ok(change.id)
    }

    /// Changes applied since the last call.
    pub fn applied(&mut self) -> impl Iterator<Item = Applied> + '_ {
        std::iter::from_fn(|| self.rx.pop().ok())
    }
}

impl Inbox {
    /// At the boundary of cycle `k` (experiment time `t`): applies every change due by
    /// `k`, earliest cycle first, then in the order sent. Returns whether any was. One
    /// atomic load when none waits; no lock, no allocation.
    #[inline]
    pub fn apply(
        &mut self,
        k: u64,
        t: f64,
        controller: &mut dyn Controller,
        reference: &mut Reference,
    ) -> bool {
        while self.waiting.len() < self.waiting.capacity() {
            match self.rx.pop() {
                Ok(c) => self.waiting.push(c),
                Err(_) => break,
            }
        }
        let mut any = false;
        loop {
            let due = self
                .waiting
                .iter()
                .enumerate()
                .filter(|(_, c)| c.at_cycle <= k)
                .min_by_key(|(_, c)| (c.at_cycle, c.id))
                .map(|(i, _)| i);
            let Some(i) = due else { break };
            // Within capacity, shifting the rest down: no allocation.
            let change = self.waiting.remove(i);
            let old = match change.target {
                Target::Controller(i) => {
                    let old = controller.tunable_value(i);
                    controller.retune_one(i, change.value);
                    old
                }
                Target::Reference(i) => {
                    let old = reference.tunable_value(i);
                    reference.retune_one(i, change.value, t);
                    old
                }
            };
            let applied = Applied { change, k, old };
            if self.log.len() < self.log.capacity() {
                self.log.push(applied);
            }
            // A control thread that stopped reading loses only its answer; the log keeps it.
            let _ = self.tx.push(applied);
            any = true;
        }
        any
    }

    /// The changes applied this run (after it).
    pub fn records(&self) -> Vec<ChangeRecord> {
        self.log.iter().map(ChangeRecord::from).collect()
    }

    /// Changes sent but never applied: the run ended before their cycle.
    pub fn pending(&self) -> usize {
        self.waiting.len() + self.rx.slots()
    }
}

/// One changeable number of a run.
#[derive(Clone, Debug, Serialize)]
pub struct Knob {
    /// Its name: the controller's own (`kp`), the reference's with `reference.` before it.
    pub name: String,
    /// Where it is.
    #[serde(skip)]
    pub target: Target,
    /// The range its value must have.
    #[serde(skip)]
    pub tunable: Tunable,
    /// The range in words.
    pub range: String,
    /// Its value now (as far as the control thread has heard).
    pub value: f64,
}

/// A run's changeable numbers, for the control thread.
#[derive(Clone, Debug)]
pub struct Knobs {
    list: Vec<Knob>,
    nyquist: f64,
}

impl Knobs {
    /// The numbers `controller` and `reference` of experiment `exp` let change.
    pub fn of(exp: &Experiment, controller: &dyn Controller, reference: &Reference) -> Self {
        Self::of_rate(exp.file.rate_hz, controller, reference)
    }

    /// As [`Knobs::of`], for a run at `rate_hz`.
    pub fn of_rate(rate_hz: f64, controller: &dyn Controller, reference: &Reference) -> Self {
        let mut list = Vec::new();
        for (i, t) in controller.tunables().iter().enumerate() {
            list.push(Knob {
                name: t.name.to_owned(),
                target: Target::Controller(i),
                tunable: *t,
                range: t.range(),
                value: controller.tunable_value(i),
            });
        }
        for (i, t) in reference.tunables().iter().enumerate() {
            list.push(Knob {
                name: format!("reference.{}", t.name),
                target: Target::Reference(i),
                tunable: *t,
                range: t.range(),
                value: reference.tunable_value(i),
            });
        }
        Self {
            list,
            nyquist: 0.5 * rate_hz,
        }
    }

    /// The numbers, with their values now.
    pub fn list(&self) -> &[Knob] {
        &self.list
    }

    /// The knob `name` if `value` is what the experiment file could have said for it;
    /// else why not, naming both.
    pub fn check(&self, name: &str, value: f64) -> Result<&Knob, String> {
        let Some(knob) = self.list.iter().find(|k| k.name == name) else {
            let names: Vec<_> = self.list.iter().map(|k| k.name.as_str()).collect();
            return Err(format!(
                "{name:?} is not a number this run can change; it can change {}",
                if names.is_empty() {
                    "nothing".to_owned()
                } else {
                    names.join(", ")
                }
            ));
        };
        let refused = |why: String| format!("{name} = {value} refused: {why}");
        knob.tunable
            .check(value)
            .map_err(|e| refused(e.reason.clone()))?;
        let signal = matches!(name, "reference.amplitude" | "reference.offset");
        let bound = if signal { MAX_SIGNAL } else { MAX_NUMBER };
        if value.abs() > bound {
            return Err(refused(format!("must be within ±{bound:e}")));
        }
        if name == "reference.frequency" && value >= self.nyquist {
            return Err(refused(format!(
                "{value} Hz is beyond Nyquist ({} Hz at this run's rate)",
                self.nyquist
            )));
        }
        Ok(knob)
    }

    /// Notes an applied change's new value.
    pub fn note(&mut self, applied: &Applied) {
        if let Some(k) = self
            .list
            .iter_mut()
            .find(|k| k.target == applied.change.target)
        {
            k.value = applied.change.value;
        }
    }

    /// A checked change of `name` to `value` from `who` for cycle `at_cycle` (0: next).
    pub fn change(
        &self,
        name: &str,
        value: f64,
        who: &str,
        at_cycle: u64,
    ) -> Result<Change, String> {
        let knob = self.check(name, value)?;
        Ok(Change {
            id: 0,
            target: knob.target,
            value,
            at_cycle,
            name: Label::new(&knob.name),
            who: Label::new(who),
        })
    }
}

/// A change an experiment file schedules (`[[tuning]]`): the manifest's list, given back.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledChange {
    /// The cycle it takes effect at.
    pub at_cycle: u64,
    /// What changes (`kp`, `reference.frequency`).
    pub name: String,
    /// The new value.
    pub value: f64,
}

/// What a client asks for in a `CONTROL_SET` request (JSON).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetRequest {
    /// What to change.
    pub name: String,
    /// The new value.
    pub value: f64,
    /// Who asks.
    #[serde(default)]
    pub who: Option<String>,
    /// The cycle it is for (absent: the next one).
    #[serde(default)]
    pub at_cycle: Option<u64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prepared(controller: &str) -> crate::experiment::Prepared {
        let text = crate::experiment_text::PiFfSine::new("t", "lockstep", 10_000.0, 0.1)
            .kp(3.0)
            .text();
        let text = if controller == "pi-ff" {
            text
        } else {
            text.replace("[controller]", controller)
        };
        Experiment::parse(&text, "t.toml")
            .unwrap()
            .prepare()
            .unwrap()
    }

    #[test]
    fn names_ranges_and_refusals_are_the_files() {
        let p = prepared("pi-ff");
        let knobs = Knobs::of(&p.experiment, &*p.controller, &p.reference);
        let names: Vec<_> = knobs.list().iter().map(|k| k.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "kp",
                "ki",
                "g",
                "reference.amplitude",
                "reference.frequency",
                "reference.offset"
            ]
        );
        assert_eq!(knobs.list()[0].value, 3.0);
        assert_eq!(
            knobs.check("kp", -1.0).unwrap_err(),
            "kp = -1 refused: must be finite and >= 0, got -1"
        );
        assert!(knobs.check("kp", f64::NAN).is_err());
        let e = knobs.check("reference.frequency", 5_000.0).unwrap_err();
        assert!(e.contains("Nyquist (5000 Hz"), "{e}");
        let e = knobs.check("reference.amplitude", 2e6).unwrap_err();
        assert!(e.contains("within"), "{e}");
        let e = knobs.check("mu", 1.0).unwrap_err();
        assert!(
            e.contains("it can change kp, ki, g, reference.amplitude"),
            "{e}"
        );
        assert!(knobs.check("ki", 0.0).is_ok());
    }

    #[test]
    fn the_cycle_takes_changes_in_order_at_their_cycles_and_logs_them() {
        let mut p = prepared("pi-ff");
        let mut knobs = Knobs::of(&p.experiment, &*p.controller, &p.reference);
        let (mut mb, mut inbox) = mailbox();
        mb.send(knobs.change("kp", 1.0, "test", 0).unwrap())
            .unwrap();
        mb.send(knobs.change("ki", 20.0, "test", 5).unwrap())
            .unwrap();
        mb.send(
            knobs
                .change("reference.offset", 2.0, "a long who ".repeat(9).as_str(), 5)
                .unwrap(),
        )
        .unwrap();
        let mut taken = Vec::new();
        for k in 0..10 {
            let t = k as f64 * 1e-4;
            if inbox.apply(k, t, &mut *p.controller, &mut p.reference) {
                taken.push(k);
            }
        }
        assert_eq!(taken, [0, 5]);
        for a in mb.applied() {
            knobs.note(&a);
        }
        let values: Vec<_> = knobs.list().iter().map(|k| k.value).collect();
        assert_eq!(&values[..3], [1.0, 20.0, 1.0]);
        assert_eq!(values[5], 2.0);
        let log = inbox.records();
        assert_eq!(log.len(), 3);
        assert_eq!((log[0].k, log[0].old, log[0].new), (0, 3.0, 1.0));
        assert_eq!(log[0].at_cycle, None);
        assert_eq!((log[1].k, log[1].at_cycle), (5, Some(5)));
        assert_eq!(log[2].who.len(), WHO_BYTES);
        assert_eq!(p.controller.tunable_value(1), 20.0);
        assert_eq!(inbox.pending(), 0);
    }

    #[test]
    fn a_change_for_a_later_cycle_does_not_hold_back_one_for_the_next() {
        let mut p = prepared("pi-ff");
        let knobs = Knobs::of(&p.experiment, &*p.controller, &p.reference);
        let (mut mb, mut inbox) = mailbox();
        mb.send(knobs.change("kp", 1.0, "test", 100).unwrap())
            .unwrap();
        mb.send(knobs.change("ki", 2.0, "test", 0).unwrap())
            .unwrap();
        mb.send(knobs.change("g", 0.5, "test", 100).unwrap())
            .unwrap();
        let mut at = Vec::new();
        for k in 0..200 {
            if inbox.apply(k, 0.0, &mut *p.controller, &mut p.reference) {
                at.push(k);
            }
        }
        assert_eq!(at, [0, 100]);
        let names: Vec<_> = inbox.records().into_iter().map(|r| (r.name, r.k)).collect();
        assert_eq!(
            names,
            [("ki".into(), 0), ("kp".into(), 100), ("g".into(), 100)]
        );
    }

    #[test]
    fn a_run_takes_a_bounded_number_of_changes_and_says_so() {
        let p = prepared("pi-ff");
        let knobs = Knobs::of(&p.experiment, &*p.controller, &p.reference);
        let (mut mb, _inbox) = mailbox();
        let c = knobs.change("kp", 1.0, "test", 1_000_000).unwrap();
        let mut refused = None;
        for _ in 0..100 {
            if let Err(e) = mb.send(c) {
                refused = Some(e);
                break;
            }
        }
        assert!(refused.unwrap().contains("waiting for their cycles"));
    }

    #[test]
    fn labels_cut_at_a_character_boundary() {
        let l: Label<4> = Label::new("µµµ");
        assert_eq!(l.as_str(), "µµ");
        let l: Label<5> = Label::new("µµµ");
        assert_eq!(l.as_str(), "µµ");
    }
}
