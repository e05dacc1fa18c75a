//! The wiring of `srt-console`: the backends this binary is built with. The runtime knows
//! no particular backend and the screen knows no simulator; only this crate puts the
//! simulator behind the runtime's factory, so that the end-to-end and UI tests start the
//! same console the binary does.

use std::sync::Arc;

use srt_runtime::factory::Backends;
use srt_runtime::replay::ReplayFactory;

pub mod sim;

/// Every backend this console is built with, by kind: the simulator, and the replay of a
/// control record (`backend = "replay"`, `[replay] record = "…"`).
pub fn backends() -> Backends {
    Backends::new()
        .with(Arc::new(sim::SimFactory))
        .with(Arc::new(ReplayFactory))
}
