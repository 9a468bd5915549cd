//! `plan`, `select`, `solve`: from a scene file to a validated joint trajectory.

use anyhow::Context as _;
use holoplan_proto::pb;

use crate::{
    cli::{PlanArgs, SelectArgs, SolveArgs, TimeLawArg},
    rpc::{Client, failed},
    scene::SceneFile,
    view::{PlanView, SelectionView, SolveView, emit},
};

/// Runs `plan`: reads the scene file, applies the flags, prints the candidate table.
pub(crate) async fn plan(client: &mut Client, args: PlanArgs, json: bool) -> anyhow::Result<()> {
    let file = SceneFile::read(&args.scene)?;
    let mut request = file.to_plan_request(&args.session)?;
    if let Some(n) = args.candidates {
        request.candidates = n;
    }
    if let Some(n) = args.iterations {
        request.iterations = n;
    }
    if args.seed.is_some() {
        request.seed = args.seed;
    }
    let response = client
        .plan_candidates(request)
        .await
        .with_context(failed("PlanCandidates"))?
        .into_inner();
    emit(&PlanView::new(&response), json);
    Ok(())
}

/// Runs `select`.
pub(crate) async fn select(
    client: &mut Client,
    args: SelectArgs,
    json: bool,
) -> anyhow::Result<()> {
    let response = client
        .select_path(pb::SelectPathRequest {
            session_id: args.session,
            candidate_id: args.candidate,
        })
        .await
        .with_context(failed("SelectPath"))?
        .into_inner();
    emit(&SelectionView::new(response.selection.as_ref()), json);
    Ok(())
}

/// The SolveIK request for the session's selected candidate.
pub(crate) fn solve_request(args: &SolveArgs) -> pb::SolveIkRequest {
    let time_law = match args.time_law {
        TimeLawArg::Cosine => pb::TimeLaw::Cosine,
        TimeLawArg::TimeOptimal => pb::TimeLaw::TimeOptimal,
    };
    pb::SolveIkRequest {
        session_id: args.session.clone(),
        poses: Vec::new(),
        start_joints_rad: Vec::new(),
        seed: args.seed,
        options: None,
        time_law: time_law as i32,
        speed_fraction: args.speed_fraction.unwrap_or(0.0),
    }
}

/// Runs `solve`. An unreachable or invalid trajectory is an answer, printed as such, but the
/// command then exits non-zero so that scripts stop before `execute`.
pub(crate) async fn solve(client: &mut Client, args: SolveArgs, json: bool) -> anyhow::Result<()> {
    let response = client
        .solve_ik(solve_request(&args))
        .await
        .with_context(failed("SolveIK"))?
        .into_inner();
    let view = SolveView::new(&response);
    emit(&view, json);
    anyhow::ensure!(
        view.valid && !view.trajectory_id.is_empty(),
        "the trajectory is not executable (see above)"
    );
    Ok(())
}
