//! `adr-mvs run --profile`: time and multiply-accumulates per network block and stage, summed
//! over tiles and worker threads, collected through the kernel's profile hooks
//! (`adr_mvs_kernel::profile`) with the host's clock.

use adr_mvs_kernel::profile::{self, Block, Event};
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A block and its stage (0-based; `None` for FPN and NDR).
pub type BlockKey = (Block, Option<u8>);

/// What one block took over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tally {
    /// Time inside the block, summed over workers (CPU seconds, not wall).
    pub time: Duration,
    /// Multiply-accumulates its operators reported.
    pub macs: u64,
    /// Times the block ran (tiles x views, for one stage).
    pub calls: u64,
}

static TOTALS: Mutex<BTreeMap<BlockKey, Tally>> = Mutex::new(BTreeMap::new());

thread_local! {
    /// The blocks entered and not yet left on this worker: key, start, MACs so far.
    static OPEN: RefCell<Vec<(BlockKey, Instant, u64)>> = const { RefCell::new(Vec::new()) };
}

fn hook(event: Event) {
    match event {
        Event::Enter { block, stage } => {
            OPEN.with(|o| o.borrow_mut().push(((block, stage), Instant::now(), 0)));
        }
        Event::Macs(n) => OPEN.with(|o| {
            if let Some(top) = o.borrow_mut().last_mut() {
                top.2 = top.2.saturating_add(n);
            }
        }),
        Event::Exit => {
            let Some((key, started, macs)) = OPEN.with(|o| o.borrow_mut().pop()) else {
                return;
            };
            let elapsed = started.elapsed();
            let mut totals = TOTALS.lock().unwrap_or_else(|e| e.into_inner());
            let t = totals.entry(key).or_default();
            t.time += elapsed;
            t.macs = t.macs.saturating_add(macs);
            t.calls += 1;
        }
    }
}

/// Starts collecting: installs the hook (once per process) and clears earlier totals.
pub fn start() {
    profile::set_hook(hook);
    TOTALS.lock().unwrap_or_else(|e| e.into_inner()).clear();
}

/// The totals so far, in network order (FPN, then per stage DRP, cost, U-Net, readout, then
/// NDR).
pub fn totals() -> Vec<(BlockKey, Tally)> {
    let totals = TOTALS.lock().unwrap_or_else(|e| e.into_inner());
    let mut rows: Vec<(BlockKey, Tally)> = totals.iter().map(|(k, t)| (*k, *t)).collect();
    let order = |(b, s): &BlockKey| match b {
        Block::Fpn => (0, 0),
        Block::Ndr => (2, 0),
        _ => (1, s.map_or(0, |s| 10 * u32::from(s)) + *b as u32),
    };
    rows.sort_by_key(|(k, _)| order(k));
    rows
}

fn name((block, stage): &BlockKey) -> String {
    match stage {
        Some(s) => format!("stage {} {}", s + 1, block.name()),
        None => block.name().to_string(),
    }
}

fn gmacs_per_s(t: &Tally) -> f64 {
    let s = t.time.as_secs_f64();
    if s > 0.0 {
        t.macs as f64 / 1e9 / s
    } else {
        0.0
    }
}

/// The profile table: per block and stage, then per block over the stages, then the total.
pub fn table(rows: &[(BlockKey, Tally)]) -> String {
    let total: f64 = rows.iter().map(|(_, t)| t.time.as_secs_f64()).sum();
    let mut out = String::from(
        "profile (CPU seconds summed over workers)\nblock                 calls    time s   share     GMAC   GMAC/s\n",
    );
    let mut line = |what: &str, t: &Tally| {
        let s = t.time.as_secs_f64();
        let share = if total > 0.0 { 100.0 * s / total } else { 0.0 };
        out.push_str(&format!(
            "{what:<20} {:>7} {:>9.3} {:>6.1} % {:>8.2} {:>8.2}\n",
            t.calls,
            s,
            share,
            t.macs as f64 / 1e9,
            gmacs_per_s(t)
        ));
    };
    for (k, t) in rows {
        line(&name(k), t);
    }
    for block in Block::ALL {
        let staged: Vec<&Tally> = rows
            .iter()
            .filter(|((b, s), _)| *b == block && s.is_some())
            .map(|(_, t)| t)
            .collect();
        if staged.len() > 1 {
            let sum = staged.iter().fold(Tally::default(), |a, t| Tally {
                time: a.time + t.time,
                macs: a.macs + t.macs,
                calls: a.calls + t.calls,
            });
            line(&format!("all stages {}", block.name()), &sum);
        }
    }
    let all = rows.iter().fold(Tally::default(), |a, (_, t)| Tally {
        time: a.time + t.time,
        macs: a.macs + t.macs,
        calls: a.calls + t.calls,
    });
    line("total", &all);
    out
}

/// One block's row of the profile in the run's JSON.
#[derive(Debug, serde::Serialize)]
pub struct ProfileJson {
    /// Block name (`FPN`, `DRP`, `cost`, `U-Net`, `readout`, `NDR`).
    pub block: &'static str,
    /// Stage, 1-based (`null` for FPN and NDR).
    pub stage: Option<u8>,
    /// Times the block ran.
    pub calls: u64,
    /// CPU seconds inside the block, summed over workers.
    pub seconds: f64,
    /// Multiply-accumulates, in units of 1e9.
    pub gmac: f64,
    /// `gmac / seconds`.
    pub gmac_per_s: f64,
}

/// The profile's rows as the run's JSON writes them.
pub fn rows_json(rows: &[(BlockKey, Tally)]) -> Vec<ProfileJson> {
    rows.iter()
        .map(|((b, s), t)| ProfileJson {
            block: b.name(),
            stage: s.map(|s| s + 1),
            calls: t.calls,
            seconds: t.time.as_secs_f64(),
            gmac: t.macs as f64 / 1e9,
            gmac_per_s: gmacs_per_s(t),
        })
        .collect()
}
