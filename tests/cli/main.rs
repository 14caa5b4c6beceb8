//! End-to-end tests of the `haulmon` binary, one module per command, in one test binary so the crate
//! graph is linked once (not once per file).

mod causes;
mod common;
mod dashboard;
mod fatigue;
mod help;
mod hostile;
mod incidents;
mod live;
mod live_orders;
mod mlr;
mod orders;
mod projection;
mod replay;
mod road;
mod road_traces;
mod serve;
mod simulate;
mod site;
mod synth;
