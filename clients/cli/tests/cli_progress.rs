//! holoctl's execution progress off a terminal: with stdout and stderr piped (as in
//! `holoctl demo | tail` or a CI log), each execution prints one plain line per status change
//! and no carriage-return redraws.

mod support;

use support::TestServer;

#[test]
fn piped_progress_is_one_line_per_status_change() {
    let server = TestServer::start();
    let run = server.holoctl(&["demo"]);
    assert_eq!(run.code, Some(0), "{run:#?}");
    for (name, text) in [("stdout", &run.stdout), ("stderr", &run.stderr)] {
        assert!(
            !text.contains('\r'),
            "{name} has carriage returns: {text:?}"
        );
        assert!(
            !text.contains('\x1b'),
            "{name} has escape sequences: {text:?}"
        );
    }
    let progress: Vec<&str> = run
        .stderr
        .lines()
        .filter(|l| l.starts_with("execute: "))
        .collect();
    let label = |line: &str| line.rsplit(' ').next().unwrap_or_default().to_owned();
    // Each execution of the demo (`== ... (confirmed)` on stdout) ends DONE, and no status is
    // printed twice in a row.
    let executions = run
        .stdout
        .lines()
        .filter(|l| l.starts_with("== ") && l.ends_with("(confirmed)"))
        .count();
    assert!(executions >= 1, "{}", run.stdout);
    let done = progress.iter().filter(|l| label(l) == "DONE").count();
    assert_eq!(done, executions, "{progress:#?}\nstderr: {}", run.stderr);
    for pair in progress.windows(2) {
        assert_ne!(label(pair[0]), label(pair[1]), "{progress:#?}");
    }
    // A handful of lines per execution, not one per progress message.
    assert!(progress.len() <= 5 * executions, "{progress:#?}");
    assert!(
        progress[0].ends_with("STARTED") || progress[0].ends_with("MOVING"),
        "{progress:#?}"
    );
    assert_eq!(progress.last().map(|l| label(l)).as_deref(), Some("DONE"));
}
