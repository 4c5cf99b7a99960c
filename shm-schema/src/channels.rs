//! What each channel of the exchange is. The I/O process declares its channels in
//! [`crate::UPLINK_READY`], and the daemon takes the position and the velocity from the
//! channels declared so, never from where they sit: a DAQ card with a second analogue
//! input does not feed it to a controller as a velocity unless its configuration says so.
use iceoryx2::prelude::ZeroCopySend;

use crate::{FrameError, MAX_CHANNELS};

/// Role: no channel here.
pub const ROLE_NONE: u8 = 0;
/// Role: the measured position the loop tracks; exactly one input has it.
pub const ROLE_POSITION: u8 = 1;
/// Role: a measured velocity, offered to controllers that take one; at most one input.
pub const ROLE_VELOCITY: u8 = 2;
/// Role: another measured quantity, recorded but never fed to a controller.
pub const ROLE_MONITOR: u8 = 3;
/// Role: the actuator command; output 0 has it.
pub const ROLE_DRIVE: u8 = 4;

/// Unit: a pure number, or not stated.
pub const UNIT_NONE: u8 = 0;
/// Unit: micrometre.
pub const UNIT_MICROMETRE: u8 = 1;
/// Unit: metre.
pub const UNIT_METRE: u8 = 2;
/// Unit: volt.
pub const UNIT_VOLT: u8 = 3;
/// Unit: micrometre per second.
pub const UNIT_MICROMETRE_PER_S: u8 = 4;
/// Unit: metre per second.
pub const UNIT_METRE_PER_S: u8 = 5;

/// One channel's declaration: role, unit and a short name, NUL-padded ASCII.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct ChannelInfo {
    /// One of the `ROLE_*` values.
    pub role: u8,
    /// One of the `UNIT_*` values.
    pub unit: u8,
    /// Zero.
    pub reserved: [u8; 2],
    /// Short name, e.g. `y`, `v_true`, `ai1`.
    pub name: [u8; 12],
}

impl ChannelInfo {
    /// A declaration; the name is truncated to 12 bytes.
    pub fn new(role: u8, unit: u8, name: &str) -> Self {
        let mut n = [0u8; 12];
        let len = name.len().min(12);
        n[..len].copy_from_slice(&name.as_bytes()[..len]);
        Self {
            role,
            unit,
            reserved: [0; 2],
            name: n,
        }
    }

    /// The name as text (up to the first NUL; non-UTF-8 shows as `?`).
    pub fn name(&self) -> &str {
        let end = self.name.iter().position(|&b| b == 0).unwrap_or(12);
        core::str::from_utf8(&self.name[..end]).unwrap_or("?")
    }

    /// The role's word, `"?"` for a value this version does not define.
    pub fn role_name(&self) -> &'static str {
        role_name(self.role)
    }

    /// The unit's symbol, `"?"` for a value this version does not define.
    pub fn unit_symbol(&self) -> &'static str {
        unit_symbol(self.unit)
    }
}

/// The word for a `ROLE_*` value.
pub fn role_name(role: u8) -> &'static str {
    match role {
        ROLE_NONE => "none",
        ROLE_POSITION => "position",
        ROLE_VELOCITY => "velocity",
        ROLE_MONITOR => "monitor",
        ROLE_DRIVE => "drive",
        _ => "?",
    }
}

/// The symbol of a `UNIT_*` value (`""` for [`UNIT_NONE`]).
pub fn unit_symbol(unit: u8) -> &'static str {
    match unit {
        UNIT_NONE => "",
        UNIT_MICROMETRE => "µm",
        UNIT_METRE => "m",
        UNIT_VOLT => "V",
        UNIT_MICROMETRE_PER_S => "µm/s",
        UNIT_METRE_PER_S => "m/s",
        _ => "?",
    }
}

/// The `UNIT_*` value for a symbol as written in a configuration file (`um` and `µm`
/// both work), `None` when unknown.
pub fn unit_from_symbol(symbol: &str) -> Option<u8> {
    Some(match symbol {
        "" | "1" | "none" => UNIT_NONE,
        "um" | "µm" | "micrometre" => UNIT_MICROMETRE,
        "m" | "metre" => UNIT_METRE,
        "V" | "v" | "volt" => UNIT_VOLT,
        "um/s" | "µm/s" => UNIT_MICROMETRE_PER_S,
        "m/s" => UNIT_METRE_PER_S,
        _ => return None,
    })
}

/// Where the daemon finds what it needs in an I/O process's samples, checked once from
/// the declarations in its READY. The default declares nothing: no SAMPLE matches it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ChannelMap {
    /// Number of inputs every SAMPLE carries.
    pub n_inputs: usize,
    /// Number of outputs the I/O process drives.
    pub n_outputs: usize,
    /// Index of the position input.
    pub position: usize,
    /// Index of the velocity input, if one is declared.
    pub velocity: Option<usize>,
    /// The input declarations.
    pub inputs: [ChannelInfo; MAX_CHANNELS],
    /// The output declarations.
    pub outputs: [ChannelInfo; MAX_CHANNELS],
}

impl ChannelMap {
    /// Checks declarations: every role and unit defined, exactly one position input in a
    /// length unit, at most one velocity input in a length-per-second unit, output 0 the
    /// drive, no input with the drive role and no output with a measuring role.
    pub fn check(
        frame: &'static str,
        inputs: &[ChannelInfo],
        outputs: &[ChannelInfo],
    ) -> Result<Self, FrameError> {
        let bad = |field: &'static str, why: &'static str| FrameError::BadDeclaration {
            frame,
            field,
            why,
        };
        if inputs.is_empty() {
            return Err(bad(
                "input_channels",
                "no input declared; a position is needed",
            ));
        }
        if outputs.is_empty() {
            return Err(bad(
                "output_channels",
                "no output declared; a drive is needed",
            ));
        }
        let mut position = None;
        let mut velocity = None;
        for (i, c) in inputs.iter().enumerate() {
            if unit_symbol(c.unit) == "?" {
                return Err(bad("input_channels", "unknown unit code"));
            }
            match c.role {
                ROLE_POSITION => {
                    if position.replace(i).is_some() {
                        return Err(bad("input_channels", "more than one position input"));
                    }
                    if !matches!(c.unit, UNIT_MICROMETRE | UNIT_METRE) {
                        return Err(bad("input_channels", "the position is not in µm or m"));
                    }
                }
                ROLE_VELOCITY => {
                    if velocity.replace(i).is_some() {
                        return Err(bad("input_channels", "more than one velocity input"));
                    }
                    if !matches!(c.unit, UNIT_MICROMETRE_PER_S | UNIT_METRE_PER_S) {
                        return Err(bad("input_channels", "the velocity is not in µm/s or m/s"));
                    }
                }
                ROLE_MONITOR => {}
                ROLE_DRIVE => return Err(bad("input_channels", "an input declared as a drive")),
                _ => return Err(bad("input_channels", "unknown or missing role")),
            }
        }
        for (i, c) in outputs.iter().enumerate() {
            if unit_symbol(c.unit) == "?" {
                return Err(bad("output_channels", "unknown unit code"));
            }
            match (i, c.role) {
                (0, ROLE_DRIVE) => {}
                (0, _) => return Err(bad("output_channels", "output 0 is not the drive")),
                (_, ROLE_DRIVE | ROLE_MONITOR) => {}
                _ => return Err(bad("output_channels", "an output with a measuring role")),
            }
        }
        let Some(position) = position else {
            return Err(bad("input_channels", "no input declared as the position"));
        };
        let mut map = Self {
            n_inputs: inputs.len(),
            n_outputs: outputs.len(),
            position,
            velocity,
            inputs: [ChannelInfo::default(); MAX_CHANNELS],
            outputs: [ChannelInfo::default(); MAX_CHANNELS],
        };
        map.inputs[..inputs.len()].copy_from_slice(inputs);
        map.outputs[..outputs.len()].copy_from_slice(outputs);
        Ok(map)
    }

    /// The position input's declaration.
    pub fn position_info(&self) -> &ChannelInfo {
        &self.inputs[self.position]
    }

    /// The drive output's declaration.
    pub fn drive_info(&self) -> &ChannelInfo {
        &self.outputs[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pos() -> ChannelInfo {
        ChannelInfo::new(ROLE_POSITION, UNIT_MICROMETRE, "y")
    }
    fn drive() -> ChannelInfo {
        ChannelInfo::new(ROLE_DRIVE, UNIT_VOLT, "u")
    }

    #[test]
    fn position_and_velocity_are_found_by_role_not_place() {
        let vel = ChannelInfo::new(ROLE_VELOCITY, UNIT_MICROMETRE_PER_S, "v");
        let mon = ChannelInfo::new(ROLE_MONITOR, UNIT_VOLT, "ai1");
        let m = ChannelMap::check("Uplink", &[mon, vel, pos()], &[drive()]).unwrap();
        assert_eq!((m.position, m.velocity, m.n_inputs), (2, Some(1), 3));
        let m = ChannelMap::check("Uplink", &[pos(), mon], &[drive()]).unwrap();
        assert_eq!(m.velocity, None, "a monitor input is never a velocity");
        assert_eq!(m.position_info().name(), "y");
        assert_eq!(m.drive_info().unit_symbol(), "V");
    }

    #[test]
    fn bad_declarations_are_refused_with_the_reason() {
        let cases: [(&[ChannelInfo], &[ChannelInfo], &str); 8] = [
            (&[], &[drive()], "no input declared"),
            (&[pos()], &[], "no output declared"),
            (
                &[ChannelInfo::default()],
                &[drive()],
                "unknown or missing role",
            ),
            (&[pos(), pos()], &[drive()], "more than one position"),
            (
                &[ChannelInfo::new(ROLE_POSITION, UNIT_VOLT, "y")],
                &[drive()],
                "not in µm or m",
            ),
            (
                &[ChannelInfo::new(ROLE_MONITOR, UNIT_VOLT, "ai0")],
                &[drive()],
                "no input declared as the position",
            ),
            (&[pos()], &[pos()], "output 0 is not the drive"),
            (
                &[ChannelInfo::new(ROLE_POSITION, 77, "y")],
                &[drive()],
                "unknown unit code",
            ),
        ];
        for (inputs, outputs, why) in cases {
            let e = ChannelMap::check("Uplink", inputs, outputs).unwrap_err();
            assert!(e.to_string().contains(why), "{e} should say {why}");
        }
    }

    #[test]
    fn unit_symbols_round_trip() {
        for u in [
            UNIT_NONE,
            UNIT_MICROMETRE,
            UNIT_METRE,
            UNIT_VOLT,
            UNIT_METRE_PER_S,
        ] {
            assert_eq!(unit_from_symbol(unit_symbol(u)), Some(u));
        }
        assert_eq!(unit_from_symbol("furlong"), None);
    }
}
