//! Pass/fail bookkeeping: one line per check over semihosting, a final tally.

use core::fmt;
use cortex_m_semihosting::hprintln;

/// Counts checks and prints one line for each.
#[derive(Default)]
pub struct Report {
    passed: u32,
    failed: u32,
}

impl Report {
    /// Record one check: `ok` decides pass or fail, `detail` is printed after the name.
    pub fn check(&mut self, name: &str, ok: bool, detail: fmt::Arguments<'_>) {
        if ok {
            self.passed += 1;
        } else {
            self.failed += 1;
        }
        hprintln!("{} {}: {}", if ok { "ok  " } else { "FAIL" }, name, detail);
    }

    /// Record a numeric check: passes when `worst <= tol` (NaN fails).
    pub fn within(
        &mut self,
        name: &str,
        worst: f64,
        tol: f64,
        unit: &str,
        what: fmt::Arguments<'_>,
    ) {
        self.check(
            name,
            worst <= tol,
            format_args!("{what}, worst {worst:.3e} {unit} (tol {tol:.1e})"),
        );
    }

    /// Checks passed so far.
    pub fn passed(&self) -> u32 {
        self.passed
    }

    /// Checks failed so far.
    pub fn failed(&self) -> u32 {
        self.failed
    }
}

/// `max` that keeps NaN, so a NaN error fails its check instead of vanishing.
pub fn worse(a: f64, b: f64) -> f64 {
    if b.is_nan() || b > a {
        b
    } else {
        a
    }
}
