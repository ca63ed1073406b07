//! A minimal progress bar on standard error (no dependency; safe to update from many threads).
//! On a terminal it redraws one line; into a file or pipe it writes a line every 10 %.

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// Counts finished items of a long step and redraws one status line on stderr.
pub struct Progress {
    label: String,
    total: u64,
    done: AtomicU64,
    start: Instant,
    last_draw: Mutex<Instant>,
    quiet: bool,
    terminal: bool,
}

impl Progress {
    /// A bar for `total` items; `quiet` suppresses all drawing (for tests and pipes).
    pub fn new(label: impl Into<String>, total: u64, quiet: bool) -> Self {
        let now = Instant::now();
        Progress {
            label: label.into(),
            total,
            done: AtomicU64::new(0),
            start: now,
            last_draw: Mutex::new(now),
            quiet,
            terminal: std::io::stderr().is_terminal(),
        }
    }

    /// Marks `n` more items done and redraws at most ten times a second.
    pub fn inc(&self, n: u64) {
        let done = self.done.fetch_add(n, Ordering::Relaxed) + n;
        if self.quiet {
            return;
        }
        let mut last = self.last_draw.lock().unwrap_or_else(|e| e.into_inner());
        if !self.terminal {
            // One line per 10 % step crossed.
            let step = |d: u64| d * 10 / self.total.max(1);
            if step(done) != step(done - n) && done < self.total {
                self.draw(done);
                eprintln!();
            }
            return;
        }
        if done < self.total && last.elapsed().as_millis() < 100 {
            return;
        }
        *last = Instant::now();
        self.draw(done);
    }

    fn draw(&self, done: u64) {
        let total = self.total.max(1);
        let frac = done as f64 / total as f64;
        let width = 30;
        let filled = ((frac * width as f64) as usize).min(width);
        let elapsed = self.start.elapsed().as_secs_f64();
        let left = if done > 0 {
            elapsed / done as f64 * (total.saturating_sub(done)) as f64
        } else {
            0.0
        };
        let mut err = std::io::stderr().lock();
        let _ = write!(
            err,
            "{}{} [{}{}] {}/{} {:.0}s elapsed, {:.0}s left ",
            if self.terminal { "\r" } else { "" },
            self.label,
            "#".repeat(filled),
            "-".repeat(width - filled),
            done,
            self.total,
            elapsed,
            left
        );
        let _ = err.flush();
    }

    /// Items done so far.
    pub fn done(&self) -> u64 {
        self.done.load(Ordering::Relaxed)
    }

    /// Seconds since the bar was created.
    pub fn elapsed_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Ends the line (call once when the step is over).
    pub fn finish(&self) {
        if !self.quiet {
            self.draw(self.done());
            eprintln!();
        }
    }
}
