//! The stateless checks of a wire command against the validated configuration (finite, within
//! the stroke, known kind and mode, speed in range): what comes out is a [`ValidCommand`] the
//! control thread can apply as is. Anything that depends on the loop's state (a fault, a
//! shutdown) is the control thread's to refuse. Here, beside the spec it checks against, so
//! that it is a small pure function (fuzzed in `fuzz/`).

use crate::{GripperSpec, Spec};
use microgrip_control::arm::Mode;
use microgrip_wire::{Arm, Command, CommandKind, Reason, Rejection, Shaping};

/// A command that passed [`validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ValidCommand {
    /// Deflection setpoints per arm, inside the stroke, and the reference speed (um/s, finite,
    /// within the configured maximum; 0 = the maximum).
    /// `shaping`: the feedforward for this motion (`Default`: the mode's configured default;
    /// `On` only when the config has a feedforward).
    SetDeflections {
        um: [f64; 2],
        speed_um_s: f64,
        shaping: Shaping,
    },
    SetMode(Mode),
    Stop,
    ClearFault,
}

/// What validation needs to know of the configuration.
#[derive(Clone, Copy, Debug)]
pub struct CommandLimits {
    pub gripper: GripperSpec,
    pub max_speed_um_s: f64,
    /// The config has a feedforward path (`controller.feedforward`).
    pub feedforward: bool,
}

impl CommandLimits {
    pub fn from_spec(s: &Spec) -> Self {
        CommandLimits {
            gripper: s.gripper,
            max_speed_um_s: s.controller.max_speed_um_s,
            feedforward: s.controller.arms[0].feedforward.is_some(),
        }
    }
}

/// The openings the stroke admits (um): both arms' symmetric deflections
/// (`GripperSpec::deflections_for`) inside their strokes.
pub fn opening_range_um(g: &GripperSpec) -> (f64, f64) {
    let d_low = g
        .arms
        .iter()
        .map(|a| a.min_deflection_um)
        .fold(f64::MIN, f64::max);
    let d_high = g
        .arms
        .iter()
        .map(|a| a.max_deflection_um)
        .fold(f64::MAX, f64::min);
    (g.rest_gap_um - 2.0 * d_high, g.rest_gap_um - 2.0 * d_low)
}

/// The command as the control thread may apply it, or why not, with the limit it broke.
pub fn validate(c: &Command, p: &CommandLimits) -> Result<ValidCommand, Rejection> {
    let speed = |s: f64| {
        if !s.is_finite() {
            Err(Rejection::new(Reason::NotFinite))
        } else if s < 0.0 || s > p.max_speed_um_s {
            Err(Rejection::new(Reason::BadSpeed).with_limit(None, s, 0.0, p.max_speed_um_s))
        } else {
            Ok(s)
        }
    };
    let in_stroke = |um: [f64; 2]| {
        if um.iter().any(|v| !v.is_finite()) {
            return Err(Rejection::new(Reason::NotFinite));
        }
        for (i, (v, a)) in um.iter().zip(&p.gripper.arms).enumerate() {
            if *v < a.min_deflection_um || *v > a.max_deflection_um {
                return Err(Rejection::new(Reason::OutOfRange).with_limit(
                    Some(Arm::from_index(i)),
                    *v,
                    a.min_deflection_um,
                    a.max_deflection_um,
                ));
            }
        }
        Ok(um)
    };
    let shaping = |code: u8| match Shaping::from_code(code) {
        Some(s @ (Shaping::Default | Shaping::Off)) => Ok(s),
        // The two-degree-of-freedom path exists only where the config designed it.
        Some(Shaping::On) if p.feedforward => Ok(Shaping::On),
        _ => Err(Rejection::new(Reason::BadShaping)),
    };
    match CommandKind::from_code(c.kind) {
        Some(kind @ (CommandKind::SetOpening | CommandKind::SetDeflections)) => {
            // An opening is a symmetric pair of deflections; both then pass the same checks,
            // and a refusal names the opening's range.
            let um = if kind == CommandKind::SetOpening {
                if !c.opening_um.is_finite() {
                    return Err(Rejection::new(Reason::NotFinite));
                }
                let um = p.gripper.deflections_for(c.opening_um);
                in_stroke(um).map_err(|r| {
                    let (low, high) = opening_range_um(&p.gripper);
                    match r.reason {
                        Reason::OutOfRange => r.with_limit(None, c.opening_um, low, high),
                        _ => r,
                    }
                })?
            } else {
                in_stroke([c.left_um, c.right_um])?
            };
            Ok(ValidCommand::SetDeflections {
                um,
                speed_um_s: speed(c.speed_um_s)?,
                shaping: shaping(c.shaping)?,
            })
        }
        Some(CommandKind::SetMode) => Mode::from_code(c.mode)
            .map(ValidCommand::SetMode)
            .ok_or(Rejection::new(Reason::UnknownMode)),
        Some(CommandKind::Stop) => Ok(ValidCommand::Stop),
        Some(CommandKind::ClearFault) => Ok(ValidCommand::ClearFault),
        None => Err(Rejection::new(Reason::UnknownCommand)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> CommandLimits {
        CommandLimits::from_spec(&crate::Config::embedded_default())
    }

    fn cmd(kind: CommandKind) -> Command {
        Command {
            id: 7,
            kind: kind.code(),
            ..Command::default()
        }
    }

    #[test]
    fn opening_maps_to_symmetric_deflections() {
        let c = Command {
            opening_um: 95.0,
            ..cmd(CommandKind::SetOpening)
        };
        assert_eq!(
            validate(&c, &limits()),
            Ok(ValidCommand::SetDeflections {
                um: [2.5, 2.5],
                speed_um_s: 0.0,
                shaping: Shaping::Default,
            })
        );
    }

    #[test]
    fn bad_commands_get_their_reason() {
        let p = limits();
        let open = |opening_um: f64, speed_um_s: f64| Command {
            opening_um,
            speed_um_s,
            ..cmd(CommandKind::SetOpening)
        };
        let defl = |left_um: f64, right_um: f64| Command {
            left_um,
            right_um,
            ..cmd(CommandKind::SetDeflections)
        };
        let cases = [
            (open(f64::NAN, 0.0), Reason::NotFinite),
            (open(f64::INFINITY, 0.0), Reason::NotFinite),
            (open(50.0, 0.0), Reason::OutOfRange),
            (defl(7.0, 0.0), Reason::OutOfRange),
            (defl(1.0, -f64::INFINITY), Reason::NotFinite),
            (open(99.0, -1.0), Reason::BadSpeed),
            (open(99.0, 1e9), Reason::BadSpeed),
            (open(99.0, f64::NAN), Reason::NotFinite),
            (
                Command {
                    mode: 17,
                    ..cmd(CommandKind::SetMode)
                },
                Reason::UnknownMode,
            ),
            (
                Command {
                    kind: 99,
                    ..Command::default()
                },
                Reason::UnknownCommand,
            ),
            (
                Command {
                    shaping: 9,
                    ..open(99.0, 0.0)
                },
                Reason::BadShaping,
            ),
        ];
        for (c, want) in cases {
            assert_eq!(validate(&c, &p).map_err(|r| r.reason), Err(want), "{c:?}");
        }
    }

    /// A refusal names the limit it broke: the opening's or the arm's range, the maximum
    /// speed, with the value refused.
    #[test]
    fn a_refusal_names_the_range_and_the_value() {
        let p = limits();
        let (low, high) = opening_range_um(&p.gripper);
        // The embedded default: rest gap 100 um, strokes -5..5 um: openings 90..110 um.
        assert_eq!((low, high), (90.0, 110.0));
        let r = validate(
            &Command {
                opening_um: 50.0,
                ..cmd(CommandKind::SetOpening)
            },
            &p,
        )
        .unwrap_err();
        assert_eq!(
            r.limit.map(|l| (l.value, l.low, l.high)),
            Some((50.0, 90.0, 110.0))
        );
        assert_eq!(r.arm, None);
        assert!(
            r.to_string()
                .contains("the opening 50 um is outside the configured stroke: 90 to 110 um"),
            "{r}"
        );
        let r = validate(
            &Command {
                left_um: 1.0,
                right_um: 7.0,
                ..cmd(CommandKind::SetDeflections)
            },
            &p,
        )
        .unwrap_err();
        assert_eq!(r.arm, Some(Arm::Right));
        assert!(
            r.to_string().contains("the right arm's deflection 7 um"),
            "{r}"
        );
        let r = validate(
            &Command {
                opening_um: 95.0,
                speed_um_s: 1e9,
                ..cmd(CommandKind::SetOpening)
            },
            &p,
        )
        .unwrap_err();
        let max = p.max_speed_um_s;
        assert!(
            r.to_string()
                .contains(&format!("at most the configured maximum, {max} um/s")),
            "{r}"
        );
    }
}
