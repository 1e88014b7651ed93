//! Grid expansion and RunId stability.

use ctin_exp::plan::{RunId, expand};
use ctin_exp::spec::Grid;
use std::collections::BTreeSet;
use std::path::Path;

fn plan(text: &str) -> ctin_exp::plan::Plan {
    expand(&Grid::parse(Path::new("g.yaml"), text.to_string()).unwrap()).unwrap()
}

const GRID: &str = "\
name: g
base:
  train: { epochs: 5, lr: 5e-4 }
  model: { preset: tiny }
axes:
  model.name: [r_resnet, r_tcn]
  train.batch_size: [16, 32, 64]
seeds: [1, 2]
";

#[test]
fn plan_size_is_the_product_of_axes_and_seeds() {
    let p = plan(GRID);
    assert_eq!(p.runs.len(), 2 * 3 * 2);
    let ids: BTreeSet<_> = p.runs.iter().map(|r| r.id.clone()).collect();
    assert_eq!(ids.len(), p.runs.len(), "RunIds are unique");
    assert_eq!(p.axis_keys, vec!["model.name", "train.batch_size"]);
}

#[test]
fn order_is_axes_in_file_order_last_fastest_seeds_innermost() {
    let p = plan(GRID);
    let labels: Vec<&str> = p.runs.iter().map(|r| r.label.as_str()).collect();
    assert_eq!(labels[0], "model.name=r_resnet train.batch_size=16 seed=1");
    assert_eq!(labels[1], "model.name=r_resnet train.batch_size=16 seed=2");
    assert_eq!(labels[2], "model.name=r_resnet train.batch_size=32 seed=1");
    assert_eq!(labels[6], "model.name=r_tcn train.batch_size=16 seed=1");
    assert_eq!(p, plan(GRID), "expansion is deterministic");
}

#[test]
fn run_ids_ignore_key_order_and_number_spelling() {
    let reordered = "\
seeds: [1, 2]
axes:
  model.name: [r_resnet, r_tcn]
  train.batch_size: [16, 32, 64]
base:
  model: { preset: tiny }
  train: { lr: 0.0005, epochs: 5 }
name: g
";
    let a: BTreeSet<RunId> = plan(GRID).runs.into_iter().map(|r| r.id).collect();
    let b: BTreeSet<RunId> = plan(reordered).runs.into_iter().map(|r| r.id).collect();
    assert_eq!(a, b);
}

#[test]
fn run_id_is_the_same_whether_a_value_comes_from_base_or_an_axis() {
    let from_base = plan("name: g\nbase: { model: { name: r_tcn } }\n");
    let from_axis = plan("name: h\naxes:\n  model.name: [r_tcn]\n");
    assert_eq!(from_base.runs[0].id, from_axis.runs[0].id);
}

#[test]
fn run_ids_change_with_any_setting() {
    let a = plan("name: g\n").runs[0].id.clone();
    let b = plan("name: g\nbase: { train: { epochs: 99 } }\n").runs[0]
        .id
        .clone();
    let c = plan("name: g\nseeds: [1]\n").runs[0].id.clone();
    assert_ne!(a, b);
    assert_ne!(a, c);
    assert!(RunId::is_valid(&a.0));
}

#[test]
fn pinned_run_id_of_the_defaults() {
    // Pinned so that an accidental change of the canonical form (which would orphan every
    // result users have) fails a test. Change it only together with RESULT_SCHEMA.
    let id = plan("name: g\n").runs[0].id.clone();
    assert_eq!(id.0, "397a2ff9bae476df");
    assert_eq!(
        id,
        plan("name: other\ndescription: x\n").runs[0].id.clone(),
        "the grid name is not part of a RunId"
    );
}

#[test]
fn runs_that_resolve_to_the_same_spec_are_refused() {
    let grid = Grid::parse(
        Path::new("g.yaml"),
        "name: g\naxes:\n  loss: [mse, mse]\n".into(),
    )
    .unwrap();
    let error = expand(&grid).unwrap_err();
    assert!(
        error.message.contains("resolve to the same configuration"),
        "{error}"
    );
}

/// Every grid in `experiments/` plans (the paper's datasets are not on this machine: their runs
/// are listed and the missing roots reported with the path looked for), with the sizes its
/// comments promise.
#[test]
fn every_grid_in_experiments_plans() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
    let mut sizes = std::collections::BTreeMap::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "yaml") {
            let grid = Grid::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let (plan, missing) = ctin_exp::plan::expand_listing_missing(&grid)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(!plan.runs.is_empty(), "{}", path.display());
            for error in &missing {
                let text = error.to_string();
                let looked_for = plan.runs.iter().filter(|r| r.data_missing()).any(|r| {
                    let root = r.spec.dataset.root.as_deref().unwrap_or_default();
                    text.contains(&format!("{root}: dataset.root: does not exist"))
                });
                assert!(
                    looked_for,
                    "{}: a missing root names the path looked for: {text}",
                    path.display()
                );
            }
            let name = path.file_stem().unwrap().to_string_lossy().to_string();
            sizes.insert(name, (plan.runs.len(), missing.len()));
        }
    }
    let expected = [
        ("quick", (4, 0)),
        ("tumvi", (12, 0)),
        ("baselines", (4, 0)),
        // 2 training datasets × 2 models × 2 test datasets: 4 trainings, 8 evaluations.
        ("cross_dataset", (8, 0)),
        // 2 models × (pre-training, from scratch, fine-tuned) × 3 seeds.
        ("warm_start", (18, 0)),
        // 2 datasets × (8 models with MSE + CTIN × 4 losses) × 2 seeds.
        ("nightly", (48, 0)),
        ("paper_datasets", (5, 5)),
        // 5 datasets × 7 methods, each with its authors' loss.
        ("table2", (35, 5)),
        ("table3", (4, 1)),
        ("fig_attention", (20, 5)),
        ("fig_loss", (20, 5)),
    ];
    for (name, size) in expected {
        assert_eq!(
            sizes.get(name),
            Some(&size),
            "experiments/{name}.yaml: {sizes:?}"
        );
    }
    assert_eq!(
        sizes.len(),
        expected.len(),
        "a grid without a test: {sizes:?}"
    );
    let quick = ctin_exp::commands::load_plan(&dir.join("quick.yaml"), &[]).unwrap();
    assert_eq!(quick.runs.len(), 4, "quick.yaml: 2 models × 2 seeds");
    // Table 2's CTIN trains with IVL+CNL, R-LSTM and R-TCN with RoNIN's global position loss,
    // R-ResNet with MSE, all at the paper's widths and protocol.
    use ctin_exp::spec::{FrameRotation, LossKind, ModelKind};
    let table2 = Grid::load(&dir.join("table2.yaml")).unwrap();
    let (plan, _) = ctin_exp::plan::expand_listing_missing(&table2).unwrap();
    for run in &plan.runs {
        let expected = match run.spec.model.name {
            ModelKind::Ctin => LossKind::IvlCnl,
            ModelKind::RLstm | ModelKind::RTcn => LossKind::GlobalPos,
            _ => LossKind::Mse,
        };
        assert_eq!(run.spec.loss, expected, "{}", run.label);
        assert_eq!(run.spec.model.preset, ctin_exp::spec::SizePreset::Paper);
        assert_eq!(run.spec.train.patience, 30, "the paper's patience");
        assert_eq!(
            run.spec.preprocess.frame_rotation,
            FrameRotation::WindowStart,
            "{}: the paper rotates by the window's first orientation",
            run.label
        );
        assert_eq!(
            run.spec.eval.convention,
            ctin_exp::analysis::paper::PAPER_CONVENTION,
            "{}: the paper's numbers are in RoNIN's convention",
            run.label
        );
        assert_eq!(
            run.spec.baseline.pdr.align_seconds, 0.0,
            "{}: the paper's PDR sees no ground truth",
            run.label
        );
    }
    // Fig. 3: CTIN-Atts is Table 2's CTIN (IVL+CNL), and so is its convolution twin; the
    // R-ResNet variants train with R-ResNet's MSE.
    let fig3 = Grid::load(&dir.join("fig_attention.yaml")).unwrap();
    let (plan3, _) = ctin_exp::plan::expand_listing_missing(&fig3).unwrap();
    for run in &plan3.runs {
        let expected = match run.spec.model.name {
            ModelKind::Ctin | ModelKind::CtinConv => LossKind::IvlCnl,
            _ => LossKind::Mse,
        };
        assert_eq!(run.spec.loss, expected, "{}", run.label);
        if run.spec.model.name == ModelKind::Ctin {
            assert!(
                plan.runs.iter().any(|r| r.id == run.id),
                "{}: Fig. 3's CTIN-Atts is Table 2's CTIN",
                run.label
            );
        }
    }
    // Table 3's runs are Table 2's.
    let table3 = Grid::load(&dir.join("table3.yaml")).unwrap();
    let (plan3, _) = ctin_exp::plan::expand_listing_missing(&table3).unwrap();
    for run in &plan3.runs {
        assert!(plan.runs.iter().any(|r| r.id == run.id), "{}", run.label);
    }
}

#[test]
fn durations_round_to_the_unit_shown() {
    use ctin_exp::estimate::human_duration;
    assert_eq!(human_duration(0.4), "0 s");
    assert_eq!(human_duration(59.4), "59 s");
    assert_eq!(human_duration(59.6), "1 min");
    assert_eq!(human_duration(3569.0), "59 min");
    assert_eq!(human_duration(3599.0), "1 h 0 min");
    assert_eq!(human_duration(7.5 * 3600.0), "7 h 30 min");
    assert_eq!(human_duration(86_399.0), "1 d 0 h");
    assert_eq!(human_duration(30.0 * 3600.0), "1 d 6 h");
}
