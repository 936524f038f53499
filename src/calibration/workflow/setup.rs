//! The thesis' manual set-up, before the measured steps (section 5.6): "The lens aperture is
//! completely opened as a short exposure time is required in the application. The image is
//! focused with a textured target. The polarizing filter, if present in the lens, is rotated
//! until the image is at its dimmest." Nothing here can be measured or set through the camera:
//! each is a prompt the operator confirms, or skips (a headless or scripted run skips them all),
//! and either way the outcome is kept with a note ([`ManualRecord`]).

/// A manual set-up step, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ManualStep {
    Aperture,
    Focus,
    Polariser,
}

impl ManualStep {
    pub const ALL: [ManualStep; 3] = [
        ManualStep::Aperture,
        ManualStep::Focus,
        ManualStep::Polariser,
    ];

    /// The step's mark: `a`, `b`, `c` (the measured steps are numbered 1 to 8).
    pub fn letter(self) -> char {
        (b'a' + self as u8) as char
    }

    pub fn title(self) -> &'static str {
        match self {
            ManualStep::Aperture => "open the aperture",
            ManualStep::Focus => "focus on texture",
            ManualStep::Polariser => "polariser to its dimmest",
        }
    }

    /// What the operator does, and why.
    pub fn instruction(self) -> &'static str {
        match self {
            ManualStep::Aperture => {
                "open the lens aperture completely: the exposure must stay short (Eq. 22), so the \
                 light and the gain set the brightness, not the aperture"
            }
            ManualStep::Focus => {
                "put a textured target (print, a millimetre grid) under the scanner and turn the \
                 focus ring until the texture is sharpest, in the corners as well as the centre"
            }
            ManualStep::Polariser => {
                "if the lens has a polarising filter, turn it until the image is at its dimmest \
                 (crossed with the light's filter: specular highlights on a glossy object vanish); \
                 then put the scanner on the plain white target"
            }
        }
    }

    pub(super) fn next(self) -> Option<ManualStep> {
        ManualStep::ALL.get(self as usize + 1).copied()
    }
}

impl std::fmt::Display for ManualStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}. {}", self.letter(), self.title())
    }
}

/// How a manual step ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ManualRecord {
    pub step: ManualStep,
    /// The operator said it was done; `false`: skipped.
    pub confirmed: bool,
    /// What is printed and shown: "confirmed by the operator" or why it was skipped.
    pub note: String,
}

impl ManualRecord {
    pub(super) fn confirmed(step: ManualStep) -> Self {
        ManualRecord {
            step,
            confirmed: true,
            note: "confirmed by the operator".into(),
        }
    }

    pub(super) fn skipped(step: ManualStep, reason: &str) -> Self {
        ManualRecord {
            step,
            confirmed: false,
            note: format!("skipped ({reason}): not confirmed, check it by hand before scanning"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_steps_run_in_the_thesis_order_and_are_lettered() {
        let shown: Vec<String> = ManualStep::ALL.iter().map(|s| s.to_string()).collect();
        assert_eq!(
            shown,
            [
                "a. open the aperture",
                "b. focus on texture",
                "c. polariser to its dimmest"
            ]
        );
        assert_eq!(ManualStep::Aperture.next(), Some(ManualStep::Focus));
        assert_eq!(ManualStep::Focus.next(), Some(ManualStep::Polariser));
        assert_eq!(ManualStep::Polariser.next(), None);
        for s in ManualStep::ALL {
            assert!(!s.instruction().is_empty());
        }
    }

    #[test]
    fn a_skipped_step_says_why_and_that_it_was_not_confirmed() {
        let r = ManualRecord::skipped(ManualStep::Focus, "non-interactive run");
        assert!(!r.confirmed);
        assert!(r.note.contains("non-interactive run") && r.note.contains("not confirmed"));
        assert!(ManualRecord::confirmed(ManualStep::Focus).confirmed);
    }
}
