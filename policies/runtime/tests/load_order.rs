//! Every bundle the project ships loads in any order, each order in a process of its own
//! (ONNX Runtime's library is loaded once per process, for the console's provider): `act_tiny`, `dp_tiny`, and a bundle made for
//! OpenVINO bf16 (a copy of `act_tiny` with the `[runtime]` section and provenance that
//! `quantize.py` writes). Where the library lacks the provider a bundle prefers, the bundle
//! runs on what it has and its engine says why; each bundle also passes its parity check on
//! the engine it got.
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

fn permutations<T: Clone>(items: &[T]) -> Vec<Vec<T>> {
    if items.len() <= 1 {
        return vec![items.to_vec()];
    }
    let mut out = Vec::new();
    for i in 0..items.len() {
        let mut rest = items.to_vec();
        let first = rest.remove(i);
        for mut p in permutations(&rest) {
            p.insert(0, first.clone());
            out.push(p);
        }
    }
    out
}

#[test]
fn every_shipped_bundle_loads_in_every_order_with_the_engine_it_says() {
    const TEST: &str = "every_shipped_bundle_loads_in_every_order_with_the_engine_it_says";
    let Some(order) = child_order() else {
        let orders = permutations(&[0_usize, 1, 2]);
        assert_eq!(orders.len(), 6);
        for order in &orders {
            in_child(TEST, order);
        }
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let bundles = [
        shipped("act_tiny"),
        shipped("dp_tiny"),
        openvino_bundle(tmp.path()),
    ];
    // The console's own setting, as `assets/config/console.toml` ships it.
    let options = RuntimeOptions::default();
    let mut loaded = Vec::new();
    for &i in &order {
        let dir = &bundles[i];
        let b = PolicyBundle::load(dir, &options).unwrap_or_else(|e| {
            panic!("{} in order {order:?}: {e}", dir.display());
        });
        loaded.push(b);
    }
    for b in &loaded {
        let name = b.manifest().name.as_str();
        let engine = b.engine();
        let described = engine.describe();
        println!("{name}: {described}");
        let parity = b
            .parity()
            .unwrap_or_else(|| panic!("{name} was not checked"));
        println!("  parity: {}", parity.describe());
        if name == "act_tiny_openvino" {
            if provider_available(Provider::OpenVinoBf16).unwrap() {
                assert_eq!(engine.provider, Provider::OpenVinoBf16, "{described}");
                assert!(
                    described.contains("the bundle's [runtime] provider openvino_bf16"),
                    "{described}"
                );
            } else {
                assert_eq!(engine.provider, Provider::Cpu, "{described}");
                for part in [
                    "CPU",
                    "the console's provider cpu",
                    "the bundle prefers openvino_bf16, but this process's ONNX Runtime (",
                    "chosen for the cpu provider) has no OpenVINO provider",
                ] {
                    assert!(described.contains(part), "{part:?} not in {described}");
                }
            }
        } else {
            assert_eq!(engine.provider, Provider::Cpu, "{described}");
            assert_eq!(engine.reason, "the console's provider cpu");
        }
    }
}

#[test]
fn the_console_s_own_provider_falls_back_too_and_says_so() {
    if child_order().is_some() {
        return;
    }
    let options = RuntimeOptions {
        provider: Provider::Cuda,
        ..RuntimeOptions::default()
    };
    let b = PolicyBundle::load(&shipped("act_tiny"), &options).unwrap();
    let described = b.engine().describe();
    if provider_available(Provider::Cuda).unwrap() {
        assert_eq!(b.provider(), Provider::Cuda, "{described}");
    } else {
        assert_eq!(b.provider(), Provider::Cpu, "{described}");
        assert!(
            described.contains("the console asks for cuda, but this process's ONNX Runtime"),
            "{described}"
        );
        assert!(described.contains("has no CUDA provider"), "{described}");
    }
}

#[test]
fn with_bundle_preferences_off_the_console_s_provider_runs_and_the_reason_says_so() {
    if child_order().is_some() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let options = RuntimeOptions {
        bundle_provider: false,
        ..RuntimeOptions::default()
    };
    let b = PolicyBundle::load(&openvino_bundle(tmp.path()), &options).unwrap();
    assert_eq!(b.provider(), Provider::Cpu);
    let reason = &b.engine().reason;
    assert!(
        reason.starts_with("the console's provider cpu: the bundle prefers openvino_bf16, but bundle preferences are off"),
        "{reason}"
    );
}
