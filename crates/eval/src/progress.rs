//! Progress events and the wall-time breakdown of a reproduction.
//!
//! The library never prints: it calls a `&mut dyn FnMut(Progress)` from the calling thread
//! (parallel work is cut into chunks between which the callback runs), and records how
//! long every stage took in a [`Timing`]. Timings never enter the deterministic reports.

use std::time::Instant;

use serde::{Deserialize, Serialize};

/// What kind of work a stage does (the rows of the time breakdown).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StageKind {
    /// Algorithm 1 (units: iterations).
    Train,
    /// The constant baseline's training (units: stages).
    Constant,
    /// Ours and Random on the test set, with the safety audit (units: episodes).
    Evaluate,
    /// The per-environment optimum (units: episodes).
    Optimum,
    /// Ablation runs (units: episodes).
    Ablation,
    /// Training curves (units: iterations).
    Curve,
    /// Figures (units: figures).
    Figures,
    /// Reports, configs and models written to disk (units: files).
    Reports,
}

impl StageKind {
    /// All kinds, in the order of a run.
    pub const ALL: [StageKind; 8] = [
        StageKind::Train,
        StageKind::Constant,
        StageKind::Evaluate,
        StageKind::Optimum,
        StageKind::Ablation,
        StageKind::Curve,
        StageKind::Figures,
        StageKind::Reports,
    ];

    /// A short human-readable name.
    pub fn describe(self) -> &'static str {
        match self {
            StageKind::Train => "training",
            StageKind::Constant => "best-constant baseline",
            StageKind::Evaluate => "Ours/constant/Random evaluation + audit",
            StageKind::Optimum => "global per-environment optimum",
            StageKind::Ablation => "ablations",
            StageKind::Curve => "training curves",
            StageKind::Figures => "figures",
            StageKind::Reports => "reports",
        }
    }
}

/// A progress event.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Progress {
    /// A stage begins; `total` units follow.
    Start {
        /// Kind of work.
        kind: StageKind,
        /// E.g. `train double_integrator`.
        label: String,
        /// Number of units.
        total: usize,
    },
    /// `done` of the running stage's units are complete.
    Advance {
        /// Units complete.
        done: usize,
        /// Optional detail (e.g. the training loss of the last iteration).
        message: Option<String>,
    },
    /// The running stage ended after `seconds`.
    Finish {
        /// Kind of work.
        kind: StageKind,
        /// The stage's label.
        label: String,
        /// Its wall time.
        seconds: f64,
    },
}

/// One stage's wall time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    /// Kind of work.
    pub kind: StageKind,
    /// The stage's label.
    pub label: String,
    /// Wall seconds.
    pub seconds: f64,
}

/// Where the time of a run went.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Every stage, in the order they ran.
    pub stages: Vec<StageTime>,
    /// Wall time of the whole run.
    pub wall_seconds: f64,
}

impl Timing {
    /// Total seconds of one kind of stage.
    pub fn total(&self, kind: StageKind) -> f64 {
        self.stages
            .iter()
            .filter(|s| s.kind == kind)
            .map(|s| s.seconds)
            .sum()
    }

    /// A few lines: total per kind (with its stages) and the wall time.
    pub fn summary(&self) -> String {
        let mut out = format!("wall time {:.2} s\n", self.wall_seconds);
        for kind in StageKind::ALL {
            let stages: Vec<&StageTime> = self.stages.iter().filter(|s| s.kind == kind).collect();
            if stages.is_empty() {
                continue;
            }
            let parts: Vec<String> = stages
                .iter()
                .map(|s| format!("{} {:.2} s", s.label, s.seconds))
                .collect();
            out.push_str(&format!(
                "  {:<32} {:>6.2} s  ({})\n",
                kind.describe(),
                self.total(kind),
                parts.join(", ")
            ));
        }
        out
    }
}

/// Forwards events to the caller's callback and records stage times.
pub(crate) struct Reporter<'a> {
    sink: &'a mut dyn FnMut(Progress),
    started: Instant,
    current: Option<(StageKind, String, Instant)>,
    done: usize,
    timing: Timing,
}

impl<'a> Reporter<'a> {
    pub(crate) fn new(sink: &'a mut dyn FnMut(Progress)) -> Self {
        Self {
            sink,
            started: Instant::now(),
            current: None,
            done: 0,
            timing: Timing::default(),
        }
    }

    /// Begins a stage (finishing a running one first).
    pub(crate) fn start(&mut self, kind: StageKind, label: impl Into<String>, total: usize) {
        self.finish();
        let label = label.into();
        (self.sink)(Progress::Start {
            kind,
            label: label.clone(),
            total,
        });
        self.current = Some((kind, label, Instant::now()));
        self.done = 0;
    }

    /// `units` more units of the running stage are complete.
    pub(crate) fn tick(&mut self, units: usize, message: Option<String>) {
        self.done += units;
        (self.sink)(Progress::Advance {
            done: self.done,
            message,
        });
    }

    /// Ends the running stage, if any.
    pub(crate) fn finish(&mut self) {
        if let Some((kind, label, t0)) = self.current.take() {
            let seconds = t0.elapsed().as_secs_f64();
            (self.sink)(Progress::Finish {
                kind,
                label: label.clone(),
                seconds,
            });
            self.timing.stages.push(StageTime {
                kind,
                label,
                seconds,
            });
        }
    }

    /// Seconds since the reporter was created.
    pub(crate) fn elapsed(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Ends the running stage and returns the timing with the wall time filled in.
    pub(crate) fn into_timing(mut self) -> Timing {
        self.finish();
        self.timing.wall_seconds = self.elapsed();
        self.timing
    }
}
