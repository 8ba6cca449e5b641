//! The paper's identifiability results and simulation study.

use truepose_identify::{Options, PerAxis, Problem, identify};
use truepose_model::params::{ParamId, ParamKind};
use truepose_model::{NominalFrames, builtin};
use truepose_sim::{NoiseModel, VirtualCell, paper_errors, random_configurations, rng, with_tilts};

fn names(ids: &[ParamId]) -> Vec<String> {
    ids.iter().map(|p| p.to_string()).collect()
}

#[test]
fn debug_paper() {
    let robot = builtin::ur10_paper();
    let cell = builtin::paper_cell();
    let frames = NominalFrames::from_cell(&cell, NominalFrames::paper().tracker_from_base);
    let truth = VirtualCell::<6>::new(&robot, &frames, &paper_errors(6), NoiseModel::PAPER).expect("cell");
    let mut r = rng(1);
    let qs = random_configurations(truth.truth.limits(), 30, &mut r);
    let data: Vec<_> = qs.iter().map(|q| truth.measure(q, &mut r)).collect();
    let id = identify(&Problem { robot: &robot, cell: &cell, data: &data }, &Options::default()).expect("identify");
    println!("rank {} model {} cond {}", id.analysis.rank, id.analysis.model_rank, id.analysis.condition_number);
    for g in &id.analysis.groups {
        for c in &g.combinations { println!("group {:?} -> {}", names(&g.members), c.label()); }
    }
    println!("unobs {:?}", names(&id.analysis.unobservable));
    println!("fit {:?}", id.fit);
    let model = id.model(&robot).expect("m");
    let held = random_configurations(truth.truth.limits(), 200, &mut r);
    let e = PerAxis::against_model(&model, &truth.truth, &held);
    println!("held-out vs truth {:?}", e);
    for est in &id.estimates { println!("{} {:.4} ± {:.4}", est.id, est.id.unit().to_surface(est.value), est.id.unit().to_surface(est.sigma)); }
    let _ = with_tilts; let _ = ParamKind::X;
}
