//! `calibrate`: point pairs from `--pair WX,WY,WZ=BX,BY,BZ` flags and/or a pairs file, sent as
//! one Calibrate request; prints the fit.

use std::path::Path;

use anyhow::Context as _;
use holoplan_proto::pb;
use serde::Deserialize;

use crate::{
    cli::CalibrateArgs,
    rpc::{Client, failed},
    scene::Format,
    view::{CalibrationView, emit},
};

/// Parses `WX,WY,WZ=BX,BY,BZ` (world point = base point, metres).
pub(crate) fn parse_pair(text: &str) -> anyhow::Result<pb::CalibrationPointPair> {
    let (world, base) = text
        .split_once('=')
        .with_context(|| format!("pair {text:?}: expected WX,WY,WZ=BX,BY,BZ"))?;
    let point = |part: &str, side: &str| -> anyhow::Result<pb::Vector3> {
        let values: Vec<&str> = part.split(',').map(str::trim).collect();
        let [x, y, z] = values.as_slice() else {
            anyhow::bail!("pair {text:?}: the {side} point needs 3 comma-separated numbers");
        };
        let num = |v: &str| {
            v.parse::<f64>()
                .with_context(|| format!("pair {text:?}: {v:?} is not a number"))
        };
        Ok(pb::Vector3 {
            x: num(x)?,
            y: num(y)?,
            z: num(z)?,
        })
    };
    Ok(pb::CalibrationPointPair {
        world_m: Some(point(world, "world")?),
        base_m: Some(point(base, "base")?),
        use_measured_tool_position: false,
        weight: None,
    })
}

/// One pair in a pairs file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PairSpec {
    world_m: [f64; 3],
    #[serde(default)]
    base_m: [f64; 3],
    #[serde(default)]
    use_measured_tool_position: bool,
    weight: Option<f64>,
}

/// A pairs file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PairsFile {
    pairs: Vec<PairSpec>,
}

/// Reads a pairs file (TOML for `*.toml`, JSON otherwise).
fn read_pairs(path: &Path) -> anyhow::Result<Vec<pb::CalibrationPointPair>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let file: PairsFile = match Format::of_path(path) {
        Format::Toml => toml::from_str(&text).with_context(|| format!("{}", path.display()))?,
        Format::Json => {
            serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?
        }
    };
    let v = |[x, y, z]: [f64; 3]| pb::Vector3 { x, y, z };
    Ok(file
        .pairs
        .into_iter()
        .map(|p| pb::CalibrationPointPair {
            world_m: Some(v(p.world_m)),
            base_m: Some(v(p.base_m)),
            use_measured_tool_position: p.use_measured_tool_position,
            weight: p.weight,
        })
        .collect())
}

/// The Calibrate request for `args`.
fn request(args: &CalibrateArgs) -> anyhow::Result<pb::CalibrateRequest> {
    let mut point_pairs = Vec::new();
    if let Some(path) = &args.pairs_file {
        point_pairs.extend(read_pairs(path)?);
    }
    for text in &args.pairs {
        point_pairs.push(parse_pair(text)?);
    }
    Ok(pb::CalibrateRequest {
        session_id: args.session.clone(),
        point_pairs,
        pose_pairs: Vec::new(),
        seed: args.seed,
        outlier_threshold_m: args.outlier_threshold_m,
        max_rms_m: args.max_rms_m,
    })
}

/// Runs `calibrate`.
pub(crate) async fn run(
    client: &mut Client,
    args: CalibrateArgs,
    json: bool,
) -> anyhow::Result<()> {
    let response = client
        .calibrate(request(&args)?)
        .await
        .with_context(failed("Calibrate"))?
        .into_inner();
    emit(&CalibrationView::new(&response), json);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pair_is_world_equals_base() {
        let p = parse_pair("0.1, 0.2,0.3=-1,2e-1,3").unwrap();
        assert_eq!(
            p.world_m,
            Some(pb::Vector3 {
                x: 0.1,
                y: 0.2,
                z: 0.3
            })
        );
        assert_eq!(
            p.base_m,
            Some(pb::Vector3 {
                x: -1.0,
                y: 0.2,
                z: 3.0
            })
        );
    }

    #[test]
    fn malformed_pairs_say_what_is_wrong() {
        let msg = |t: &str| format!("{:#}", parse_pair(t).unwrap_err());
        assert!(msg("1,2,3").contains("expected WX,WY,WZ=BX,BY,BZ"));
        assert!(msg("1,2=1,2,3").contains("the world point needs 3"));
        assert!(msg("1,2,3=1,2,x").contains("\"x\" is not a number"));
    }

    #[test]
    fn pairs_file_and_flags_are_combined_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pairs.toml");
        std::fs::write(
            &path,
            "pairs = [{ world_m = [1, 2, 3], base_m = [4, 5, 6], weight = 2 },\n\
             { world_m = [0, 0, 1], use_measured_tool_position = true }]\n",
        )
        .unwrap();
        let args = CalibrateArgs {
            session: "s".into(),
            pairs: vec!["7,8,9=1,1,1".into()],
            pairs_file: Some(path),
            seed: Some(3),
            outlier_threshold_m: None,
            max_rms_m: Some(0.01),
        };
        let req = request(&args).unwrap();
        assert_eq!(req.point_pairs.len(), 3);
        assert_eq!(req.point_pairs[0].weight, Some(2.0));
        assert!(req.point_pairs[1].use_measured_tool_position);
        assert_eq!(req.point_pairs[2].world_m.unwrap().x, 7.0);
        assert_eq!(req.seed, Some(3));
        assert_eq!(req.max_rms_m, Some(0.01));
    }
}
