//! A text progress bar on stderr for executions: redrawn in place on a terminal-like stream,
//! one line per update otherwise. Drawing never fails the command.

use std::io::Write as _;

/// Width of the bar in characters.
const BAR_WIDTH: usize = 30;

/// The bar for `fraction` (clamped to [0, 1]; NaN counts as 0), with a percentage and a label:
/// `[#########---------------------]  30% MOVING`.
pub fn bar(fraction: f64, label: &str) -> String {
    let f = if fraction.is_nan() {
        0.0
    } else {
        fraction.clamp(0.0, 1.0)
    };
    // Rounding down keeps the bar from looking full before the robot is done.
    let filled = ((f * BAR_WIDTH as f64).floor() as usize).min(BAR_WIDTH);
    format!(
        "[{}{}] {:>3.0}% {label}",
        "#".repeat(filled),
        "-".repeat(BAR_WIDTH - filled),
        (f * 100.0).floor()
    )
}

/// Draws successive bars on stderr.
#[derive(Debug)]
pub struct Progress {
    enabled: bool,
    drawn: bool,
}

impl Progress {
    /// A bar that draws when `enabled` (off for `--json` runs, whose stderr scripts may read).
    pub fn new(enabled: bool) -> Self {
        Self {
            enabled,
            drawn: false,
        }
    }

    /// Redraws the bar.
    pub fn update(&mut self, fraction: f64, label: &str) {
        if !self.enabled {
            return;
        }
        let mut err = std::io::stderr().lock();
        let _ = write!(err, "\r{}\x1b[K", bar(fraction, label));
        let _ = err.flush();
        self.drawn = true;
    }

    /// Ends the bar's line.
    pub fn finish(&mut self) {
        if self.enabled && self.drawn {
            let _ = writeln!(std::io::stderr());
            self.drawn = false;
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bar_fills_with_the_fraction() {
        assert_eq!(
            bar(0.0, "STARTED"),
            format!("[{}]   0% STARTED", "-".repeat(30))
        );
        assert_eq!(bar(1.0, "DONE"), format!("[{}] 100% DONE", "#".repeat(30)));
        assert_eq!(
            bar(0.5, "MOVING"),
            format!("[{}{}]  50% MOVING", "#".repeat(15), "-".repeat(15))
        );
        // 99.9% is not shown as done.
        assert!(bar(0.999, "").contains(" 99%"));
    }

    #[test]
    fn bar_tolerates_bad_fractions() {
        assert_eq!(bar(-1.0, "x"), bar(0.0, "x"));
        assert_eq!(bar(7.0, "x"), bar(1.0, "x"));
        assert_eq!(bar(f64::NAN, "x"), bar(0.0, "x"));
    }
}
