//! srt-sim's dVRK kinematics against an independent numpy implementation of the spec's
//! formulas (`tests/crosscheck/make_kinematics.py` writes `kinematics.json`).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::{Matrix4, Point3};
use serde::Deserialize;
use srt_core::frames::{ArmId, Pose};
use srt_sim::dvrk_data::DvrkData;
use srt_sim::model::RobotModel;

#[derive(Deserialize)]
struct Arm {
    q: [f64; 6],
    world_from_rcm: [[f64; 4]; 4],
    camera_from_tool: [[f64; 4]; 4],
}

#[derive(Deserialize)]
struct Suj {
    #[serde(rename = "ECM")]
    ecm: [f64; 6],
    #[serde(rename = "PSM1")]
    psm1: [f64; 6],
    #[serde(rename = "PSM2")]
    psm2: [f64; 6],
}

#[derive(Deserialize)]
struct Case {
    suj: Suj,
    ecm: [f64; 4],
    world_from_scope: [[f64; 4]; 4],
    psm1: Arm,
    psm2: Arm,
}

#[derive(Deserialize)]
struct Vectors {
    cases: Vec<Case>,
}

fn matrix(rows: &[[f64; 4]; 4]) -> Matrix4<f64> {
    Matrix4::from_fn(|i, j| rows[i][j])
}

fn to_pose(m: &Matrix4<f64>) -> Pose {
    let rotation = nalgebra::UnitQuaternion::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
    Pose::from_parts(
        nalgebra::Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        rotation,
    )
}

fn assert_close(what: &str, pose: &Pose, expected: &[[f64; 4]; 4]) {
    let diff = (pose.to_homogeneous() - matrix(expected)).abs().max();
    assert!(
        diff < 1e-9,
        "{what}: differs by {diff:e}\nrust {}\nnumpy {}",
        pose.to_homogeneous(),
        matrix(expected)
    );
}

#[test]
fn forward_kinematics_match_numpy() {
    let text = std::fs::read_to_string(srt_tests::workspace_path(
        "tests/crosscheck/kinematics.json",
    ))
    .expect("run python3 tests/crosscheck/make_kinematics.py");
    let vectors: Vectors = serde_json::from_str(&text).unwrap();
    assert!(vectors.cases.len() >= 40);
    let model = RobotModel::from_data(&DvrkData::load_default().unwrap());
    for (i, case) in vectors.cases.iter().enumerate() {
        let world_from_scope = model.world_from_scope(&case.suj.ecm, &case.ecm);
        assert_close(
            &format!("case {i} world_from_scope"),
            &world_from_scope,
            &case.world_from_scope,
        );
        for (arm, suj, expected) in [
            (ArmId::Psm1, &case.suj.psm1, &case.psm1),
            (ArmId::Psm2, &case.suj.psm2, &case.psm2),
        ] {
            let world_from_rcm = model.suj_psm.get(arm).world_from_rcm(suj);
            assert_close(
                &format!("case {i} {arm} world_from_rcm"),
                &world_from_rcm,
                &expected.world_from_rcm,
            );
            let camera_from_tool =
                world_from_scope.inverse() * model.world_from_tool(arm, suj, &expected.q);
            assert_close(
                &format!("case {i} {arm} camera_from_tool"),
                &camera_from_tool,
                &expected.camera_from_tool,
            );
        }
    }
}

#[test]
fn inverse_kinematics_recovers_the_numpy_poses() {
    let text = std::fs::read_to_string(srt_tests::workspace_path(
        "tests/crosscheck/kinematics.json",
    ))
    .unwrap();
    let vectors: Vectors = serde_json::from_str(&text).unwrap();
    let model = RobotModel::from_data(&DvrkData::load_default().unwrap());
    let mut solved = 0;
    for case in &vectors.cases {
        for arm in [&case.psm1, &case.psm2] {
            // The numpy pose in the RCM frame; IK seeded 0.05 away in every joint.
            let rcm_from_tool = matrix(&arm.world_from_rcm).try_inverse().unwrap() * {
                let world_from_scope = matrix(&case.world_from_scope);
                world_from_scope * matrix(&arm.camera_from_tool)
            };
            let q_seed: [f64; 6] = std::array::from_fn(|j| arm.q[j] + 0.05);
            let solution = model.psm.inverse(&to_pose(&rcm_from_tool), &q_seed);
            // Seeds near a joint limit can be pushed out; those are clipped, not wrong.
            if solution.limited_joints.is_empty() {
                assert!(solution.reached(1e-7, 1e-6), "{solution:?}");
                let tip = model.psm.forward(&solution.q) * Point3::origin();
                let expected = rcm_from_tool.transform_point(&Point3::origin());
                assert!((tip - expected).norm() < 1e-7);
                solved += 1;
            }
        }
    }
    assert!(solved >= 60, "only {solved} of 80 poses solved");
}
