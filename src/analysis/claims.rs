//! Claims: the conclusions an ablation is run for ("attention helps CTIN"), each checked on the
//! paired per-sequence results and given a verdict.
//!
//! A claim says that the methods one selector picks have a smaller error than those another
//! picks, on one metric, in each dataset × test group where both are present. Claims come from
//! the paper (built in below, applied wherever a sweep has the methods they name) and from the
//! grid's `claims:` (`spec::claims`). Each (claim, dataset, group, pair of methods) is an
//! instance with:
//! - the effect: the claimed winner's improvement over the other, (other − winner) / other in
//!   %, of the means over sequences of the means over seeds, with a 95 % interval from the
//!   two-level bootstrap of `stats` (test sequences resampled in pairs, seeds within each
//!   method);
//! - Wilcoxon's signed-rank test on the per-sequence differences of the seed means, two-sided,
//!   Holm-corrected over every instance of the report (the family);
//! - the probability of improvement: the share of paired sequences the claimed winner wins
//!   (a tie counts half);
//! - the verdict: reproduced (interval above zero and the corrected test rejects at 5 %),
//!   refuted (interval below zero), inconclusive otherwise, with a sample-size hint.

use super::hypothesis::{holm, signed_rank};
use super::improvement::improvement_pct;
use super::method::null_model_has;
use super::stats::{MethodErrors, Paired, SeedSequenceErrors};
use super::{METRICS, paper};
use crate::spec::metrics::Metric;
use crate::spec::{ClaimSpec, ModelKind, Selector};
use crate::store::RunRecord;
use std::collections::{BTreeMap, BTreeSet};

/// The family-wise error rate of the corrected test.
pub const ALPHA: f64 = 0.05;

/// Where a claim comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Origin {
    /// The paper's Table 2 (accuracy per dataset and test group).
    Table2,
    /// The paper's Fig. 3 (the attention ablation).
    Fig3,
    /// The paper's Fig. 4 (the loss ablation).
    Fig4,
    /// The paper's premise that a learned model has learned something: it beats standing still.
    Floor,
    /// The grid's own `claims:`.
    Grid,
}

impl Origin {
    pub fn name(self) -> &'static str {
        match self {
            Origin::Table2 => "paper, Table 2",
            Origin::Fig3 => "paper, Fig. 3",
            Origin::Fig4 => "paper, Fig. 4",
            Origin::Floor => "null model",
            Origin::Grid => "grid",
        }
    }
}

/// Which datasets a claim applies to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Scope {
    Every,
    /// One dataset, by its report name or the name of its manifest (the label's first word).
    Only(String),
    /// One of the paper's datasets, recognised as [`paper_dataset`] recognises it.
    Papers(&'static str),
    /// Every dataset that is not one of the paper's (where the paper's own direction applies).
    NotThePapers,
}

impl Scope {
    fn admits(&self, dataset: &str) -> bool {
        match self {
            Scope::Every => true,
            Scope::Only(name) => {
                dataset == name || dataset.split_whitespace().next() == Some(name.as_str())
            }
            Scope::Papers(name) => paper_dataset(dataset) == Some(name),
            Scope::NotThePapers => paper_dataset(dataset).is_none(),
        }
    }
}

/// One claim, before it meets the results.
#[derive(Debug, Clone, PartialEq)]
pub struct Claim {
    pub origin: Origin,
    pub better: Selector,
    pub than: Vec<Selector>,
    /// Index into [`METRICS`].
    pub metric: usize,
    pub group: Option<String>,
    pub scope: Scope,
}

impl Claim {
    /// A grid's claim.
    pub fn from_spec(spec: &ClaimSpec) -> Claim {
        Claim {
            origin: Origin::Grid,
            better: spec.better.clone(),
            than: spec.than.clone(),
            metric: spec.metric.index(),
            group: spec.group.map(|g| g.name().to_string()),
            scope: spec.dataset.clone().map_or(Scope::Every, Scope::Only),
        }
    }
}

fn model(kind: ModelKind) -> Selector {
    Selector {
        conditions: vec![("model.name".into(), kind.name().into())],
        negated: Vec::new(),
    }
}

fn claim(origin: Origin, better: Selector, than: Vec<Selector>, metric: Metric) -> Claim {
    Claim {
        origin,
        better,
        than,
        metric: metric.index(),
        group: None,
        scope: Scope::Every,
    }
}

/// The paper's name of a dataset label, where the dataset is one of the paper's.
pub fn paper_dataset(dataset: &str) -> Option<&'static str> {
    paper::table_1_row(dataset).map(|row| row.dataset)
}

/// The paper's claims, in the order the report lists them.
///
/// - Table 2: CTIN against each RoNIN variant on ATE, T-RTE and D-RTE. On the paper's own
///   datasets the direction is the table's (CTIN's printed improvement: positive, CTIN better;
///   negative, the variant better, as for R-ResNet's ATE on RoNIN seen and R-TCN's T-RTE on RIDI
///   unseen, which the paper points out; zero, no claim); elsewhere CTIN better. Then each of the
///   table's networks better than SINS and than PDR on ATE.
/// - Fig. 3: CTIN better than CTIN-Conv and R-ResNet-Atts better than R-ResNet on ATE, velocity
///   MSE and PDE; CTIN-Conv better than R-ResNet and R-ResNet-Atts on ATE.
/// - Fig. 4: CTIN trained with IVL+CNL better than with MSE, IVL and CNL on ATE and D-RTE.
/// - Everywhere: every learned model better than `still` on ATE.
pub fn paper_claims() -> Vec<Claim> {
    use ModelKind::*;
    let mut claims = Vec::new();
    let networks = [RLstm, RResnet, RTcn, Ctin];
    for variant in [RLstm, RResnet, RTcn] {
        for metric in [Metric::Ate, Metric::TRte, Metric::DRte] {
            let m = metric.index();
            claims.push(Claim {
                scope: Scope::NotThePapers,
                ..claim(Origin::Table2, model(Ctin), vec![model(variant)], metric)
            });
            for row in paper::TABLE_2.iter().filter(|r| r.metric == m) {
                let pct = paper::table_2_improvement(row.dataset, row.group, m, variant.name())
                    .expect("Table 2 has every RoNIN variant");
                let (better, than) = match pct.partial_cmp(&0.0) {
                    Some(std::cmp::Ordering::Greater) => (Ctin, variant),
                    Some(std::cmp::Ordering::Less) => (variant, Ctin),
                    _ => continue,
                };
                claims.push(Claim {
                    group: Some(row.group.to_string()),
                    scope: Scope::Papers(row.dataset),
                    ..claim(Origin::Table2, model(better), vec![model(than)], metric)
                });
            }
        }
    }
    for network in networks {
        claims.push(claim(
            Origin::Table2,
            model(network),
            vec![model(Sins), model(Pdr)],
            Metric::Ate,
        ));
    }
    for metric in [Metric::Ate, Metric::VelocityMse, Metric::Pde] {
        claims.push(claim(
            Origin::Fig3,
            model(Ctin),
            vec![model(CtinConv)],
            metric,
        ));
        claims.push(claim(
            Origin::Fig3,
            model(RResnetAtts),
            vec![model(RResnet)],
            metric,
        ));
    }
    claims.push(claim(
        Origin::Fig3,
        model(CtinConv),
        vec![model(RResnet), model(RResnetAtts)],
        Metric::Ate,
    ));
    let ctin_with = |loss: &str| Selector {
        conditions: vec![
            ("model.name".into(), "ctin".into()),
            ("loss".into(), loss.into()),
        ],
        negated: Vec::new(),
    };
    for metric in [Metric::Ate, Metric::DRte] {
        claims.push(claim(
            Origin::Fig4,
            ctin_with("ivl_cnl"),
            vec![ctin_with("mse"), ctin_with("ivl"), ctin_with("cnl")],
            metric,
        ));
    }
    for learned in [RLstm, RResnet, RResnetAtts, RTcn, Ctin, CtinConv, Ridi] {
        debug_assert!(learned.is_learned());
        claims.push(claim(
            Origin::Floor,
            model(learned),
            vec![model(Still)],
            Metric::Ate,
        ));
    }
    claims
}

/// What a claim needs to know of a method besides its errors.
#[derive(Debug, Clone)]
struct MethodFacts {
    /// The resolved config its runs share, as JSON (selectors match on it).
    config: serde_json::Value,
    /// Its settings and model name (like is paired with like on these).
    axes: BTreeMap<String, String>,
    model: ModelKind,
    runs: BTreeSet<String>,
}

/// The facts of every method of the results table, by (dataset, method), read off the table's
/// own rows (so a null model comes from the same record as its rows).
fn method_facts(records: &[RunRecord]) -> BTreeMap<(String, String), MethodFacts> {
    let mut facts: BTreeMap<(String, String), MethodFacts> = BTreeMap::new();
    for row in super::table_rows(records) {
        facts
            .entry((row.dataset.clone(), row.method.clone()))
            .or_insert_with(|| {
                let mut config =
                    serde_json::to_value(&row.record.spec).expect("a RunSpec serialises");
                if row.null.is_some()
                    && let serde_json::Value::Object(sections) = &mut config
                {
                    // A null model has only the settings `null_model_has`, and its own name.
                    sections.retain(|section, _| null_model_has(&format!("{section}.")));
                    sections.insert(
                        "model".into(),
                        serde_json::json!({ "name": row.key.model.name() }),
                    );
                }
                // Pairing compares the model too (`model.name`), unless the claim varies it.
                let mut axes = row.key.settings.clone();
                axes.insert("model.name".into(), row.key.model.name().into());
                MethodFacts {
                    config,
                    axes,
                    model: row.key.model,
                    runs: BTreeSet::new(),
                }
            })
            .runs
            .insert(row.record.run_id.0.clone());
    }
    facts
}

/// A claim's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Verdict {
    Reproduced,
    Inconclusive,
    Refuted,
}

impl Verdict {
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Reproduced => "reproduced",
            Verdict::Inconclusive => "inconclusive",
            Verdict::Refuted => "refuted",
        }
    }
}

/// One claim instance with its verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct ClaimResult {
    pub origin: Origin,
    /// The claim in words (`CTIN better than R-ResNet on ATE (m)`).
    pub words: String,
    pub dataset: String,
    pub group: String,
    pub metric: usize,
    /// The methods it compared: the claimed winner, the other.
    pub better: String,
    pub than: String,
    /// The paper's own figure of the same effect where it prints one (Table 2).
    pub paper_pct: Option<f64>,
    pub sequences: usize,
    pub better_seeds: usize,
    pub than_seeds: usize,
    /// A learned method of the two has a single seed (its seed noise is unmeasured; a null
    /// model's single seed is all it has).
    pub single_seed_learned: bool,
    /// (than − better) / than in %, and its 95 % interval (NaN where nothing resamples).
    pub effect_pct: f64,
    pub low_pct: f64,
    pub high_pct: f64,
    /// Two-sided signed-rank p-value, and after Holm's correction over the report's family.
    pub p_value: f64,
    pub p_holm: f64,
    /// Share of paired sequences the claimed winner wins (ties half).
    pub prob_improvement: f64,
    /// The signed-rank statistic leans the claimed way (W⁺ above its null mean): a two-sided
    /// p-value alone could reject for the other direction.
    pub test_favours_claim: bool,
    pub verdict: Verdict,
    /// For an inconclusive verdict: what would settle it.
    pub hint: String,
    /// The RunIds of both methods' runs.
    pub runs: Vec<String>,
}

impl ClaimResult {
    /// The effect as the tables print it: `+32.4 % [+12.1, +50.3]`, the effect alone where
    /// nothing could be resampled, `–` where there is none.
    pub fn effect_text(&self) -> String {
        match (self.effect_pct.is_finite(), self.low_pct.is_finite()) {
            (true, true) => format!(
                "{:+.1} % [{:+.1}, {:+.1}]",
                self.effect_pct, self.low_pct, self.high_pct
            ),
            (true, false) => format!("{:+.1} %", self.effect_pct),
            _ => "–".into(),
        }
    }

    /// What identifies the instance across two results directories (for `compare`).
    pub fn key(&self) -> String {
        instance_key(
            &self.words,
            &self.dataset,
            &self.group,
            &self.better,
            &self.than,
        )
    }
}

/// A selector in words: each condition as `key=value`, a model named by its display name.
fn selector_words(selector: &Selector) -> String {
    selector
        .conditions
        .iter()
        .map(|(k, v)| {
            let model = ModelKind::ALL.into_iter().find(|m| m.name() == v);
            match model {
                Some(model) if k == "model.name" && !selector.negates(k) => {
                    model.display_name().to_string()
                }
                _ => selector.condition_text(k, v),
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The paper's printed figure of an instance, where it has one: Table 2's improvement of CTIN
/// over a RoNIN variant, or the improvement its errors give for the other pairs it tabulates.
fn paper_figure(
    origin: Origin,
    dataset: &str,
    group: &str,
    metric: usize,
    better: ModelKind,
    than: ModelKind,
) -> Option<f64> {
    if origin != Origin::Table2 || metric >= super::TRAJECTORY_ERRORS {
        return None;
    }
    let dataset = paper_dataset(dataset)?;
    let variant = |m: ModelKind| paper::RONIN_VARIANTS.contains(&m.name());
    if better == ModelKind::Ctin && variant(than) {
        return paper::table_2_improvement(dataset, group, metric, than.name());
    }
    let value = |m: ModelKind| paper::table_2_value(dataset, group, metric, m.name());
    Some(improvement_pct(value(than)?, value(better)?))
}

/// The like-with-like pairs of a claim in one dataset × group: a method the winner's selector
/// picks with one the other's picks that agrees with it on every other axis, where the sweep has
/// such pairs; otherwise every pair (as the paper compares CTIN with its loss against RoNIN's
/// models with theirs).
fn pairs<'a>(
    better: &[&'a String],
    than: &[&'a String],
    facts: &BTreeMap<&String, &MethodFacts>,
    keys: &BTreeSet<&str>,
) -> Vec<(&'a String, &'a String)> {
    // Alike: equal on every setting both have that the claim does not vary (a null model has
    // only the dataset's and evaluation's settings, so it is compared on those).
    let alike = |b: &String, t: &String| {
        let (b, t) = (&facts[b].axes, &facts[t].axes);
        b.iter()
            .filter(|(k, _)| !keys.contains(k.as_str()))
            .all(|(k, v)| t.get(k).is_none_or(|w| w == v))
    };
    let all: Vec<(&String, &String)> = better
        .iter()
        .flat_map(|b| than.iter().map(move |t| (*b, *t)))
        .filter(|(b, t)| b != t)
        .collect();
    super::method::like_with_like(all, |(b, t)| alike(b, t))
}

/// The claims judged on one results directory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Judged {
    /// Every instance, with its verdict.
    pub results: Vec<ClaimResult>,
    /// The grid's claims that no pair of methods of the results satisfies, in words: a
    /// selector that picks nothing is reported, not silently dropped.
    pub unmatched: Vec<String>,
}

/// Every instance of `claims` the results hold, with verdicts (Holm over all of them), in the
/// order of the claims, then dataset, group and methods.
/// `errors` is [`stats::errors_by_method`] of the records' results table.
pub fn judge(claims: &[Claim], records: &[RunRecord], errors: &MethodErrors) -> Judged {
    let mut judged = instances(claims, records, errors);
    let family = judged.results.len();
    correct(&mut judged.results, family);
    judged
}

/// The instances of `claims` with their statistics, before the family's correction.
///
/// (Long: enumerates a claim's instances (dataset × group × pair) and the methods each selector
/// picks; the loops share the per-dataset method lists.)
pub fn instances(claims: &[Claim], records: &[RunRecord], errors: &MethodErrors) -> Judged {
    let facts = method_facts(records);
    // (dataset, group) → its methods.
    let mut cells: BTreeMap<(&String, &String), Vec<&String>> = BTreeMap::new();
    for (dataset, group, method) in errors.keys() {
        cells.entry((dataset, group)).or_default().push(method);
    }
    let mut judged = Judged::default();
    let mut seen: BTreeSet<String> = BTreeSet::new();
    for claim in claims {
        for than_selector in &claim.than {
            // The settings the claim varies: keys both sides name with different values (`loss`
            // in "loss=ivl_cnl than loss=mse": the same method but for its loss), or, where
            // they share none, every key either names.
            let mut keys: BTreeSet<&str> = claim
                .better
                .conditions
                .iter()
                .filter(|(k, v)| {
                    than_selector.conditions.iter().any(|(k2, v2)| {
                        k2 == k && (v2 != v || than_selector.negates(k2) != claim.better.negates(k))
                    })
                })
                .map(|(k, _)| k.as_str())
                .collect();
            if keys.is_empty() {
                keys = claim.better.keys().chain(than_selector.keys()).collect();
            }
            let words = format!(
                "{} better than {} on {}",
                selector_words(&claim.better),
                selector_words(than_selector),
                METRICS[claim.metric].heading()
            );
            let mut matched = false;
            for ((dataset, group), methods) in &cells {
                if !claim.scope.admits(dataset) || claim.group.as_ref().is_some_and(|g| g != *group)
                {
                    continue;
                }
                let here: BTreeMap<&String, &MethodFacts> = methods
                    .iter()
                    .filter_map(|m| {
                        facts
                            .get(&((*dataset).clone(), (*m).clone()))
                            .map(|f| (*m, f))
                    })
                    .collect();
                let picked = |selector: &Selector| -> Vec<&String> {
                    here.iter()
                        .filter(|(_, f)| selector.matches(&f.config))
                        .map(|(m, _)| *m)
                        .collect()
                };
                let (better, than) = (picked(&claim.better), picked(than_selector));
                for (b, t) in pairs(&better, &than, &here, &keys) {
                    matched = true;
                    // A claim the paper and the grid both make is judged once.
                    if !seen.insert(instance_key(&words, dataset, group, b, t)) {
                        continue;
                    }
                    let key = |m: &String| ((*dataset).clone(), (*group).clone(), m.clone());
                    judged.results.push(instance(
                        claim,
                        &words,
                        dataset,
                        group,
                        (b, &errors[&key(b)], here[b]),
                        (t, &errors[&key(t)], here[t]),
                    ));
                }
            }
            if claim.origin == Origin::Grid && !matched {
                judged.unmatched.push(format!(
                    "{words}{}{}: no dataset × group of these results has a method of each side",
                    claim
                        .group
                        .as_ref()
                        .map_or(String::new(), |g| format!(", {g}")),
                    match &claim.scope {
                        Scope::Only(name) => format!(", on {name}"),
                        _ => String::new(),
                    }
                ));
            }
        }
    }
    judged
}

/// Holm's correction over a family of `family` tests (at least the instances given: `compare`
/// corrects both directories over the union of their instances, so an unchanged claim keeps
/// its verdict when the other side has more), then each instance's verdict.
pub fn correct(results: &mut [ClaimResult], family: usize) {
    let family = family.max(results.len());
    let mut p_values: Vec<f64> = results.iter().map(|r| r.p_value).collect();
    // Tests the other side has and this one lacks count as untested (p = 1).
    p_values.resize(family, 1.0);
    let adjusted = holm(&p_values);
    for (result, p_holm) in results.iter_mut().zip(adjusted) {
        result.p_holm = p_holm;
        (result.verdict, result.hint) = verdict(result, family);
    }
}

/// What identifies an instance (see [`ClaimResult::key`]).
fn instance_key(words: &str, dataset: &str, group: &str, better: &str, than: &str) -> String {
    format!("{words} | {dataset} {group} | {better} vs {than}")
}

/// The label that seeds an instance's bootstrap; the floor marks of `floor` use the same one,
/// so a † and a claim against `still` rest on the same draws and cannot disagree.
pub fn bootstrap_label(dataset: &str, group: &str, better: &str, than: &str, m: usize) -> String {
    format!("claim|{dataset}|{group}|{better}|{than}|{m}")
}

/// The improvement of `paired.other` over `paired.reference` ((reference − other) / reference,
/// in %) and its 95 % bootstrap interval, drawn with the generator of `label`; `None` where
/// nothing can be resampled.
pub fn effect_interval(paired: &Paired, label: &str) -> Option<(f64, f64, f64)> {
    let (_, effect, low, high) = paired.interval(label, improvement_pct)?;
    Some((effect, low, high))
}

/// One instance's statistics (the verdict waits for the family's correction).
fn instance(
    claim: &Claim,
    words: &str,
    dataset: &str,
    group: &str,
    better: (&String, &SeedSequenceErrors, &MethodFacts),
    than: (&String, &SeedSequenceErrors, &MethodFacts),
) -> ClaimResult {
    let m = claim.metric;
    // The other method is the reference: the effect is its error the winner removes.
    let paired = Paired::of(than.1, better.1, m);
    let seed_means = paired.seed_means();
    let differences: Vec<f64> = seed_means.iter().map(|(t, b)| t - b).collect();
    let test = signed_rank(&differences);
    let finite: Vec<f64> = differences
        .iter()
        .copied()
        .filter(|d| d.is_finite())
        .collect();
    let wins: f64 = finite
        .iter()
        .map(|d| match d.partial_cmp(&0.0) {
            Some(std::cmp::Ordering::Greater) => 1.0,
            Some(std::cmp::Ordering::Equal) => 0.5,
            _ => 0.0,
        })
        .sum();
    let label = bootstrap_label(dataset, group, better.0, than.0, m);
    let (effect_pct, low_pct, high_pct) = match effect_interval(&paired, &label) {
        Some(effect) => effect,
        None => match seed_means.as_slice() {
            [(t, b)] => (improvement_pct(*t, *b), f64::NAN, f64::NAN),
            _ => (f64::NAN, f64::NAN, f64::NAN),
        },
    };
    let mut runs: Vec<String> = better.2.runs.iter().chain(&than.2.runs).cloned().collect();
    runs.sort();
    runs.dedup();
    ClaimResult {
        origin: claim.origin,
        words: words.to_string(),
        dataset: dataset.to_string(),
        group: group.to_string(),
        metric: m,
        better: better.0.clone(),
        than: than.0.clone(),
        paper_pct: paper_figure(
            claim.origin,
            dataset,
            group,
            m,
            better.2.model,
            than.2.model,
        ),
        sequences: paired.sequences.len(),
        better_seeds: better.1.len(),
        than_seeds: than.1.len(),
        single_seed_learned: [(&better, better.1.len()), (&than, than.1.len())]
            .iter()
            .any(|(side, seeds)| side.2.model.is_learned() && *seeds < 2),
        effect_pct,
        low_pct,
        high_pct,
        p_value: test.p_value,
        p_holm: f64::NAN,
        prob_improvement: if finite.is_empty() {
            f64::NAN
        } else {
            wins / finite.len() as f64
        },
        test_favours_claim: test.w_plus > (test.n * (test.n + 1)) as f64 / 4.0,
        verdict: Verdict::Inconclusive,
        hint: String::new(),
        runs,
    }
}

/// The verdict of an instance whose corrected p-value is known (`family`: how many instances
/// the correction is over), and for an inconclusive one what would settle it. The interval's
/// half-width shrinks as 1/√n, so at the observed effect e and half-width h over n sequences
/// about n·(h/e)² sequences would bring its edge to zero; and the signed-rank test cannot reach
/// p < α/m with fewer than the n where 2/2ⁿ < α/m, whatever the effect.
fn verdict(r: &ClaimResult, family: usize) -> (Verdict, String) {
    if r.low_pct > 0.0 && r.p_holm < ALPHA && r.test_favours_claim {
        return (Verdict::Reproduced, String::new());
    }
    // The rule, and the paper's practice: the interval alone refutes (uncorrected; the
    // report's note says so).
    if r.high_pct < 0.0 {
        return (Verdict::Refuted, String::new());
    }
    // The fewest paired sequences with which the corrected two-sided test can reject at all.
    let mut test_needs = 1;
    while 2.0 * 0.5f64.powi(test_needs as i32) * family as f64 >= ALPHA {
        test_needs += 1;
    }
    let seeds = if r.single_seed_learned {
        "; ≥ 2 seeds per learned method would also measure the seed noise"
    } else {
        ""
    };
    let hint = if r.sequences == 0 {
        "the two methods share no test sequence".to_string()
    } else if !r.low_pct.is_finite() {
        format!(
            "one test sequence and one seed on a side: nothing to resample; at least {test_needs} \
             paired test sequences would let the corrected test decide{seeds}"
        )
    } else if !r.effect_pct.is_finite() || r.effect_pct == 0.0 {
        "no effect observed: more runs would not make one appear".to_string()
    } else if r.low_pct > 0.0 {
        if r.sequences < test_needs {
            format!(
                "the interval excludes zero, but the signed-rank test cannot reject over {family} \
                 claims with fewer than {test_needs} paired test sequences (here {})",
                r.sequences
            )
        } else if r.p_holm < ALPHA {
            // Significant, but the ranks lean against the claim: a few large differences carry
            // the mean while most sequences go the other way.
            format!(
                "the interval excludes zero, but the signed-rank test leans the other way (p = \
                 {:.3}): most of the {} paired sequences favour the other method",
                r.p_holm, r.sequences
            )
        } else {
            format!(
                "the interval excludes zero, the corrected test does not (p = {:.3}): more test \
                 sequences than {} would settle it",
                r.p_holm, r.sequences
            )
        }
    } else if r.sequences < 2 {
        // One sequence: the interval is the seeds' noise alone; only more sequences tell.
        format!(
            "one test sequence: the interval is the seeds' noise alone; at least {test_needs} \
             paired test sequences would let the corrected test decide"
        )
    } else {
        let half = (r.high_pct - r.low_pct) / 2.0;
        let interval_needs = (r.sequences as f64 * (half / r.effect_pct).powi(2)).ceil() as usize;
        let needed = interval_needs.max(r.sequences + 1);
        let (goal, needed) = if r.effect_pct > 0.0 {
            ("reproduce it", needed.max(test_needs))
        } else {
            ("refute it", needed)
        };
        format!(
            "at the observed effect ({:+.1} %), about {needed} paired test sequences (here {}) \
             would {goal}{seeds}",
            r.effect_pct, r.sequences
        )
    };
    (Verdict::Inconclusive, hint)
}

/// The paper's claims and the grid's own, as one list.
pub fn all_claims(grid_claims: &[ClaimSpec]) -> Vec<Claim> {
    let mut claims = paper_claims();
    claims.extend(grid_claims.iter().map(Claim::from_spec));
    claims
}
