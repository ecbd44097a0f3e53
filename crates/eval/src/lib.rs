//! Evaluation: Table I, baselines, ablations, figures and reports.
