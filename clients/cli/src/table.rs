//! The candidate table: a candidate's view ([`CandidateView`], what holoctl shows of it) and
//! the table of them, one row per candidate, columns aligned, numbers with fixed decimals so
//! that candidates compare at a glance.

use std::fmt::Write as _;

use holoplan_proto::pb;
use serde::Serialize;

/// One candidate path.
#[derive(Debug, Clone, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct CandidateView {
    /// Index in the plan.
    pub index: u32,
    /// Candidate id.
    pub candidate_id: String,
    /// Status name.
    pub status: String,
    /// Tool path length, metres.
    pub length_m: f64,
    /// Smallest clearance to an obstacle, metres.
    pub min_clearance_m: f64,
    /// Duration, seconds.
    pub duration_s: f64,
    /// IK reaches every waypoint and the arm stays clear; absent when the server did not say.
    pub reachable: Option<bool>,
    /// Why not reachable, in words.
    pub unreachable_reason: Option<String>,
    /// Waypoints in the smoothed path.
    pub waypoints: usize,
    /// RRT* iterations run.
    pub iterations_run: u32,
    /// For a collision status: the obstacle or zone in the way.
    pub blocked_by: String,
    /// Smallest whole-arm clearance along the path, metres, when computed.
    pub arm_min_clearance_m: Option<f64>,
}

impl CandidateView {
    /// The view of `c`.
    pub fn new(c: &pb::Candidate) -> Self {
        let (reachable, unreachable_reason) = match &c.reachability {
            // Not assessed (a candidate without a path): unknown, not "unreachable".
            None => (None, None),
            Some(r) if !r.checked => (None, None),
            // The server's own words, which also cover the failures that are neither IK nor a
            // contact (a joint turned too far, a limit): the arm cannot follow this path.
            Some(r) if !r.failure.is_empty() => (Some(false), Some(r.failure.clone())),
            Some(r) => {
                let mut why = Vec::new();
                if !r.ik_reachable {
                    why.push(match r.first_unreachable_sample {
                        Some(i) => format!("IK fails at sample {i}"),
                        None => "IK fails".to_owned(),
                    });
                }
                if !r.arm_clear {
                    let mut text = match r.first_colliding_sample {
                        Some(i) => format!("arm collides at sample {i}"),
                        None => "arm collides".to_owned(),
                    };
                    if !r.first_contact.is_empty() {
                        text.push_str(&format!(": {}", r.first_contact));
                    }
                    why.push(text);
                }
                let ok = r.ik_reachable && r.arm_clear;
                (Some(ok), (!ok).then(|| why.join(", ")))
            }
        };
        Self {
            index: c.index,
            candidate_id: c.candidate_id.clone(),
            status: pb::CandidateStatus::try_from(c.status)
                .map_or_else(|_| c.status.to_string(), |s| s.as_str_name().to_owned()),
            length_m: c.length_m,
            min_clearance_m: c.min_clearance_m,
            duration_s: c.duration_s,
            reachable,
            unreachable_reason,
            waypoints: c.waypoints.len(),
            iterations_run: c.iterations_run,
            blocked_by: c.blocked_by.clone(),
            arm_min_clearance_m: c.reachability.as_ref().and_then(|r| r.arm_min_clearance_m),
        }
    }

    /// Whether the operator could run this candidate: a path was found and the robot can
    /// follow it.
    pub fn usable(&self) -> bool {
        self.status == pb::CandidateStatus::Ok.as_str_name() && self.reachable == Some(true)
    }
}

/// The best candidate to run: the shortest usable one (ties go to the lower index).
pub fn best_candidate(candidates: &[CandidateView]) -> Option<&CandidateView> {
    candidates.iter().filter(|c| c.usable()).min_by(|a, b| {
        a.length_m
            .total_cmp(&b.length_m)
            .then(a.index.cmp(&b.index))
    })
}

const HEADERS: [&str; 7] = [
    "index",
    "id",
    "status",
    "length m",
    "clearance m",
    "duration s",
    "reachable",
];

/// The cells of one row, in header order.
fn cells(c: &CandidateView) -> [String; 7] {
    let has_path = c.waypoints > 0;
    let number = |v: f64, decimals: usize| {
        if !has_path {
            "-".to_owned()
        } else if v >= f64::MAX {
            // The server's "no obstacle at all" clearance (JSON has no infinity).
            "inf".to_owned()
        } else {
            format!("{v:.decimals$}")
        }
    };
    let reachable = match (c.reachable, &c.unreachable_reason) {
        (None, _) => "-".to_owned(),
        (Some(true), _) => "yes".to_owned(),
        (Some(false), Some(why)) => format!("no ({why})"),
        (Some(false), None) => "no".to_owned(),
    };
    [
        c.index.to_string(),
        c.candidate_id.clone(),
        if c.blocked_by.is_empty() {
            c.status.clone()
        } else {
            format!("{} ({})", c.status, c.blocked_by)
        },
        number(c.length_m, 3),
        number(c.min_clearance_m, 3),
        number(c.duration_s, 2),
        reachable,
    ]
}

/// The table of `candidates`, header first; numeric columns right-aligned, the last column
/// unpadded (so no line ends in spaces).
pub fn candidates(candidates: &[CandidateView]) -> String {
    let rows: Vec<[String; 7]> = candidates.iter().map(cells).collect();
    let mut widths = HEADERS.map(str::len);
    for row in &rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let right_aligned = [true, false, false, true, true, true, false];
    let mut out = String::new();
    let mut line = |cells: [&str; 7]| {
        let last = cells.len() - 1;
        for (i, cell) in cells.iter().enumerate() {
            if i > 0 {
                out.push_str("  ");
            }
            let w = widths[i];
            if i == last {
                out.push_str(cell);
            } else if right_aligned[i] {
                let _ = write!(out, "{cell:>w$}");
            } else {
                let _ = write!(out, "{cell:<w$}");
            }
        }
        out.push('\n');
    };
    line(HEADERS);
    for row in &rows {
        line(row.each_ref().map(String::as_str));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(
        index: u32,
        id: &str,
        status: &str,
        length_m: f64,
        reachable: Option<bool>,
    ) -> CandidateView {
        CandidateView {
            index,
            candidate_id: id.to_owned(),
            status: status.to_owned(),
            length_m,
            min_clearance_m: 0.0512,
            duration_s: 3.25,
            reachable,
            unreachable_reason: (reachable == Some(false))
                .then(|| "IK fails at sample 12".to_owned()),
            waypoints: if status == "OK" { 100 } else { 0 },
            iterations_run: 4000,
            blocked_by: if status == "START_IN_COLLISION" {
                "camera".to_owned()
            } else {
                String::new()
            },
            arm_min_clearance_m: None,
        }
    }

    #[test]
    fn rows_are_aligned_under_the_header() {
        let table = candidates(&[
            view(0, "p1-c0", "OK", 0.81234, Some(true)),
            view(1, "p1-c1", "OK", 12.5, Some(false)),
            view(2, "p1-c2", "NO_PATH", 0.0, None),
            view(3, "p1-c3", "START_IN_COLLISION", 0.0, None),
        ]);
        let expected = "\
index  id     status                       length m  clearance m  duration s  reachable
    0  p1-c0  OK                              0.812        0.051        3.25  yes
    1  p1-c1  OK                             12.500        0.051        3.25  no (IK fails at sample 12)
    2  p1-c2  NO_PATH                             -            -           -  -
    3  p1-c3  START_IN_COLLISION (camera)         -            -           -  -
";
        assert_eq!(table, expected);
    }

    #[test]
    fn an_empty_scene_has_infinite_clearance() {
        let mut v = view(0, "c", "OK", 1.0, Some(true));
        v.min_clearance_m = f64::MAX;
        let table = candidates(&[v]);
        assert!(table.lines().nth(1).unwrap().contains("  inf  "), "{table}");
    }

    /// A candidate the arm cannot follow for a joint turn (IK reached every sample and the arm
    /// was clear) is not reachable, in the server's words.
    #[test]
    fn a_failure_that_is_neither_ik_nor_a_contact_is_not_reachable() {
        let c = pb::Candidate {
            status: pb::CandidateStatus::ArmBlocked as i32,
            reachability: Some(pb::Reachability {
                checked: true,
                ik_reachable: true,
                arm_clear: true,
                failure: "sample 7: joint 0 turns more than pi beyond the start-to-goal difference"
                    .into(),
                ..Default::default()
            }),
            ..Default::default()
        };
        let v = CandidateView::new(&c);
        assert_eq!(v.reachable, Some(false));
        assert!(
            v.unreachable_reason
                .unwrap()
                .starts_with("sample 7: joint 0")
        );
        let ok = pb::Candidate {
            reachability: Some(pb::Reachability {
                checked: true,
                ik_reachable: true,
                arm_clear: true,
                ..Default::default()
            }),
            ..c
        };
        assert_eq!(CandidateView::new(&ok).reachable, Some(true));
    }

    #[test]
    fn empty_plan_is_just_the_header() {
        let table = candidates(&[]);
        assert_eq!(table.lines().count(), 1);
        assert!(table.starts_with("index  id  status"));
        assert!(table.lines().all(|l| !l.ends_with(' ')));
    }
}
