//! Condition names of `host-sim relight`: the renderer's lightings and affine maps
//! (`static`, `local`, `global`, `local_global`, `flashlight`, `light`, `dark`) and
//! camera modifiers (`gain`, `white_balance`, `noise`, `response`, `gamma`), joined by
//! `-`.

use crate::data::synth::{Affine, Lighting};
use crate::{Error, Result};

/// A camera modifier: a change of the recording camera rather than of the light.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Modifier {
    /// Another exposure gain (darker or brighter, with clipping).
    Gain,
    /// Per-channel gains of another white balance.
    WhiteBalance,
    /// Signal-dependent sensor noise.
    Noise,
    /// Another response curve (gamma and contrast) from linear to display values.
    Response,
    /// A power law on the display values.
    Gamma,
}

impl Modifier {
    /// All modifiers, in the order they are applied and named.
    pub const ALL: [Modifier; 5] = [
        Modifier::Gain,
        Modifier::WhiteBalance,
        Modifier::Noise,
        Modifier::Response,
        Modifier::Gamma,
    ];

    /// The name on the command line and in folder names.
    pub fn name(self) -> &'static str {
        match self {
            Modifier::Gain => "gain",
            Modifier::WhiteBalance => "white_balance",
            Modifier::Noise => "noise",
            Modifier::Response => "response",
            Modifier::Gamma => "gamma",
        }
    }
}

/// One relit condition: a lighting, camera modifiers and an optional affine map.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Condition {
    /// The lighting.
    pub lighting: Lighting,
    /// Camera modifiers, sorted, each at most once.
    pub modifiers: Vec<Modifier>,
    /// The paper's affine map of the 8-bit result, if any.
    pub affine: Option<Affine>,
}

/// Default `--conditions` of `host-sim relight`.
pub const DEFAULT_CONDITIONS: &str = "static,local,global,local_global,flashlight,light,dark,gain,white_balance,noise,response,gamma";

impl Condition {
    /// The canonical condition: the original frames.
    pub const CANONICAL: &'static str = "static";

    /// Whether this is the original frame unchanged.
    pub fn is_identity(&self) -> bool {
        self.lighting == Lighting::Static && self.modifiers.is_empty() && self.affine.is_none()
    }

    /// The folder name: the lighting (left out when `static` and something follows),
    /// then the modifiers in [`Modifier::ALL`] order, then `light` / `dark`, joined by
    /// `-`: `static`, `local`, `gamma`, `local-noise`, `global-dark`.
    pub fn name(&self) -> String {
        let mut parts: Vec<&str> = Vec::new();
        if self.lighting != Lighting::Static || self.is_identity() {
            parts.push(self.lighting.name());
        }
        parts.extend(self.modifiers.iter().map(|m| m.name()));
        parts.extend(self.affine.map(Affine::name));
        parts.join("-")
    }

    /// Parses a name: `-`-separated parts, at most one lighting (first), modifiers and at
    /// most one affine map in any order, each once.
    ///
    /// # Errors
    /// [`Error::Usage`] naming the bad part and listing the valid ones.
    pub fn parse(text: &str) -> Result<Condition> {
        let bad = |why: String| {
            Error::Usage(format!(
                "condition {text:?}: {why}; a condition is LIGHTING[-MODIFIER...][-light|-dark] \
                 with LIGHTING one of static, local, global, local_global, flashlight and \
                 MODIFIER one of gain, white_balance, noise, response, gamma (e.g. local-noise, \
                 gamma, global-dark)"
            ))
        };
        let mut c = Condition {
            lighting: Lighting::Static,
            modifiers: Vec::new(),
            affine: None,
        };
        for (k, part) in text.trim().split('-').enumerate() {
            if let Some(l) = Lighting::ALL.into_iter().find(|l| l.name() == part) {
                if k > 0 {
                    return Err(bad(format!("the lighting {part:?} must come first")));
                }
                c.lighting = l;
            } else if let Some(m) = Modifier::ALL.into_iter().find(|m| m.name() == part) {
                if c.modifiers.contains(&m) {
                    return Err(bad(format!("{part:?} is given twice")));
                }
                c.modifiers.push(m);
            } else if let Some(a) = [Affine::Light, Affine::Dark]
                .into_iter()
                .find(|a| a.name() == part)
            {
                if c.affine.is_some() {
                    return Err(bad("more than one affine map".into()));
                }
                c.affine = Some(a);
            } else {
                return Err(bad(format!("unknown part {part:?}")));
            }
        }
        c.modifiers.sort();
        Ok(c)
    }

    /// Parses a comma-separated list, which must hold the canonical condition `static`.
    /// Empty entries and duplicates (by name) are errors.
    ///
    /// # Errors
    /// [`Error::Usage`] naming the bad entry.
    pub fn parse_list(text: &str) -> Result<Vec<Condition>> {
        let out = crate::convert::parse_condition_list(text, Condition::parse, Condition::name)?;
        if !out.iter().any(Condition::is_identity) {
            return Err(Error::Usage(format!(
                "--conditions {text:?}: the canonical condition `static` (the original frames, \
                 the training target) must be listed"
            )));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_in_canonical_order() {
        for c in Condition::parse_list(DEFAULT_CONDITIONS).unwrap() {
            assert_eq!(Condition::parse(&c.name()).unwrap(), c);
        }
        let c = Condition::parse("flashlight-noise-gain-dark").unwrap();
        assert_eq!(c.name(), "flashlight-gain-noise-dark");
        assert_eq!(Condition::parse("static-gamma").unwrap().name(), "gamma");
        assert_eq!(Condition::parse("static-light").unwrap().name(), "light");
        assert!(Condition::parse("static").unwrap().is_identity());
        for bad in [
            "sunny",
            "noise-local",
            "gain-gain",
            "light-dark",
            "",
            "local--noise",
        ] {
            assert!(Condition::parse(bad).is_err(), "{bad:?} accepted");
        }
        assert!(Condition::parse_list("local,noise")
            .unwrap_err()
            .to_string()
            .contains("canonical condition"));
        assert!(Condition::parse_list("static,gamma,static-gamma")
            .unwrap_err()
            .to_string()
            .contains("twice"));
    }
}
