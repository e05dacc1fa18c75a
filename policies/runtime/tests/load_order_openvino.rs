//! The console set to OpenVINO (`[policies] provider = "openvino_fp32"`): its provider
//! chooses the library, the OpenVINO build in `.venv-openvino/` where `setup.sh --openvino`
//! made one (CI does). Every shipped bundle then loads in every order, each on the engine
//! its engine line names: the fp32 bundles on OpenVINO fp32, the bundle made for OpenVINO
//! bf16 on bf16; without that build the library is the CPU one and every bundle falls back
//! to the CPU provider, saying why. Each passes its parity check on the engine it got. Its
//! own test binary: the library is loaded once per process.
//!
//! Needs ONNX Runtime: `policies/tools/setup.sh` installs it (CI runs it).
#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::print_stdout,
    missing_docs
)]

mod common;

use common::{child_order, in_child, openvino_bundle, shipped};
use srt_policy::PolicyBundle;
use srt_policy::runtime::{Provider, RuntimeOptions, provider_available};

/// Set where the OpenVINO build must be there (CI installs it): its absence then fails
/// instead of testing the CPU fallback.
const REQUIRE_ENV: &str = "SRT_REQUIRE_OPENVINO";

const TEST: &str = "with_the_console_on_openvino_every_order_loads_each_on_the_engine_it_says";

#[test]
fn with_the_console_on_openvino_every_order_loads_each_on_the_engine_it_says() {
    let Some(order) = child_order() else {
        // Each order in a process of its own: the library is chosen once per process.
        for order in [
            [0, 1, 2],
            [0, 2, 1],
            [1, 0, 2],
            [1, 2, 0],
            [2, 0, 1],
            [2, 1, 0],
        ] {
            in_child(TEST, &order);
        }
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let bundles = [
        shipped("act_tiny"),
        shipped("dp_tiny"),
        openvino_bundle(tmp.path()),
    ];
    let options = RuntimeOptions {
        provider: Provider::OpenVinoFp32,
        ..RuntimeOptions::default()
    };
    let loaded: Vec<PolicyBundle> = order
        .iter()
        .map(|&i| {
            PolicyBundle::load(&bundles[i], &options)
                .unwrap_or_else(|e| panic!("{} in order {order:?}: {e}", bundles[i].display()))
        })
        .collect();
    // Asked once the library is loaded (for the first provider: the console's).
    let openvino = provider_available(Provider::OpenVinoFp32).unwrap();
    assert!(
        openvino || std::env::var_os(REQUIRE_ENV).is_none(),
        "{REQUIRE_ENV} is set but this process's ONNX Runtime has no OpenVINO provider \
         (policies/tools/setup.sh --openvino makes .venv-openvino/)"
    );
    if !openvino {
        println!("no OpenVINO build of ONNX Runtime: testing the CPU fallback");
    }
    for b in loaded {
        let name = b.manifest().name.clone();
        let described = b.engine().describe();
        println!("{name}: {described}");
        println!("  parity: {}", b.parity().expect("checked").describe());
        if openvino {
            let want = if name == "act_tiny_openvino" {
                Provider::OpenVinoBf16
            } else {
                Provider::OpenVinoFp32
            };
            assert_eq!(b.provider(), want, "{described}");
        } else {
            assert_eq!(b.provider(), Provider::Cpu, "{described}");
            assert!(
                described.contains(
                    "the console asks for openvino_fp32, but this process's ONNX Runtime ("
                ) && described.ends_with("has no OpenVINO provider"),
                "{described}"
            );
        }
    }
}
