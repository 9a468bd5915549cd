//! Execution progress on stderr: an indicatif bar on a terminal, and on anything else (a pipe, a
//! log file) one plain line per status change, so `holoctl demo | tail` or a CI log gets a few
//! readable lines instead of hundreds of carriage-return redraws. Drawing never fails the
//! command.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The bar's length in steps: per mille of the trajectory.
const STEPS: u64 = 1000;

/// The bar's steps for `fraction`, clamped to [0, 1] (NaN counts as 0) and rounded down, so
/// the bar never looks full before the robot is done.
pub fn steps(fraction: f64) -> u64 {
    let f = if fraction.is_nan() {
        0.0
    } else {
        fraction.clamp(0.0, 1.0)
    };
    ((f * STEPS as f64).floor() as u64).min(STEPS)
}

/// The line printed off a terminal when the status becomes `label`: `execute: 40% MOVING`.
pub fn status_line(fraction: f64, label: &str) -> String {
    format!("execute: {:>3}% {label}", steps(fraction) / 10)
}

#[derive(Debug)]
enum Mode {
    /// `--json`: nothing on stderr for scripts to trip on.
    Off,
    /// stderr is a terminal: indicatif draws (and rate-limits) the bar in place.
    Bar(ProgressBar),
    /// stderr is not a terminal: one line per status change.
    Lines { last: Option<String> },
}

/// Progress of one execution.
#[derive(Debug)]
pub struct Progress {
    mode: Mode,
}

impl Progress {
    /// Progress that shows when `enabled` (off for `--json` runs, whose stderr scripts may
    /// read): a bar if stderr is a terminal, status lines otherwise.
    pub fn new(enabled: bool) -> Self {
        if !enabled {
            return Self { mode: Mode::Off };
        }
        // indicatif's stderr target draws only on a terminal: a hidden bar means "not one".
        let bar = ProgressBar::with_draw_target(Some(STEPS), ProgressDrawTarget::stderr());
        if bar.is_hidden() {
            return Self {
                mode: Mode::Lines { last: None },
            };
        }
        if let Ok(style) = ProgressStyle::with_template("[{bar:30}] {percent:>3}% {msg}") {
            bar.set_style(style.progress_chars("#>-"));
        }
        Self {
            mode: Mode::Bar(bar),
        }
    }

    /// Reports the robot at `fraction` of the trajectory in status `label`.
    pub fn update(&mut self, fraction: f64, label: &str) {
        match &mut self.mode {
            Mode::Off => {}
            Mode::Bar(bar) => {
                if bar.message() != label {
                    bar.set_message(label.to_owned());
                }
                bar.set_position(steps(fraction));
            }
            Mode::Lines { last } => {
                if last.as_deref() != Some(label) {
                    eprintln!("{}", status_line(fraction, label));
                    *last = Some(label.to_owned());
                }
            }
        }
    }

    /// Ends the bar's line (it stays on screen with its last state).
    pub fn finish(&mut self) {
        if let Mode::Bar(bar) = &self.mode
            && !bar.is_finished()
        {
            bar.abandon();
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
    fn steps_follow_the_fraction_rounded_down() {
        assert_eq!(steps(0.0), 0);
        assert_eq!(steps(0.5), 500);
        assert_eq!(steps(1.0), STEPS);
        // 99.95% is not shown as done.
        assert_eq!(status_line(0.9995, "MOVING"), "execute:  99% MOVING");
        assert_eq!(status_line(1.0, "DONE"), "execute: 100% DONE");
    }

    #[test]
    fn steps_tolerate_bad_fractions() {
        assert_eq!(steps(-1.0), 0);
        assert_eq!(steps(7.0), STEPS);
        assert_eq!(steps(f64::NAN), 0);
    }
}
