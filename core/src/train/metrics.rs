//! The metrics log of a training run (JSON lines, one record per `log_every` steps) and its
//! loss-curve plot (SVG).
use super::TrainError;
use crate::model::Losses;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::string::{String, ToString};
use std::vec;
use std::vec::Vec;

/// File name of the metrics log in a run's folder.
pub const METRICS_FILE: &str = "metrics.jsonl";
/// File name of the loss-curve plot.
pub const PLOT_FILE: &str = "loss.svg";

/// The scalar losses of one step.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepLosses {
    pub total: f64,
    pub action: f64,
    pub structure: Option<f64>,
    pub subprompt: Option<f64>,
}

impl StepLosses {
    pub fn read(l: &Losses) -> Self {
        let f = |t: &burn::tensor::Tensor<1>| t.clone().into_scalar::<f32>() as f64;
        StepLosses {
            total: f(&l.total),
            action: f(&l.action),
            structure: l.structure.as_ref().map(f),
            subprompt: l.subprompt.as_ref().map(f),
        }
    }
}

/// Means over the steps since the last record.
#[derive(Clone, Debug, Default)]
pub struct Accumulator {
    n: usize,
    samples: usize,
    sum: [f64; 4],
    has: [bool; 2],
}

impl Accumulator {
    pub fn add(&mut self, l: &StepLosses, batch: usize) {
        self.n += 1;
        self.samples += batch;
        self.sum[0] += l.total;
        self.sum[1] += l.action;
        if let Some(s) = l.structure {
            self.sum[2] += s;
            self.has[0] = true;
        }
        if let Some(s) = l.subprompt {
            self.sum[3] += s;
            self.has[1] = true;
        }
    }

    pub fn take(&mut self, step: usize, epoch: u64, lr: f64, elapsed_s: f64) -> Record {
        let n = self.n.max(1) as f64;
        let r = Record {
            step,
            epoch,
            lr,
            elapsed_s,
            total: self.sum[0] / n,
            action: self.sum[1] / n,
            structure: self.has[0].then_some(self.sum[2] / n),
            subprompt: self.has[1].then_some(self.sum[3] / n),
            samples: self.samples,
        };
        *self = Accumulator::default();
        r
    }
}

/// One line of the metrics log.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Record {
    pub step: usize,
    pub epoch: u64,
    pub lr: f64,
    /// Training time so far (resumed runs included).
    pub elapsed_s: f64,
    pub total: f64,
    /// L1 of the (scaled) action chunk.
    pub action: f64,
    /// Structure loss (eq. 7).
    pub structure: Option<f64>,
    pub subprompt: Option<f64>,
    /// Samples since the previous record.
    pub samples: usize,
}

/// The metrics log of a run.
pub struct MetricsLog {
    path: PathBuf,
    records: Vec<Record>,
}

impl MetricsLog {
    /// Opens the log in `dir`; when resuming, keeps the records up to the checkpoint.
    pub fn open(dir: &Path, resume: bool) -> Result<Self, TrainError> {
        let path = dir.join(METRICS_FILE);
        let mut records = Vec::new();
        if resume {
            if let Ok(text) = std::fs::read_to_string(&path) {
                records = text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
            }
        }
        let mut log = MetricsLog { path, records };
        log.rewrite()?;
        Ok(log)
    }

    /// The last record of the log in `dir`, read without touching the file.
    pub fn read_last(dir: &Path) -> Option<Record> {
        let text = std::fs::read_to_string(dir.join(METRICS_FILE)).ok()?;
        text.lines().filter_map(|l| serde_json::from_str(l).ok()).next_back()
    }

    fn rewrite(&mut self) -> Result<(), TrainError> {
        let mut text = String::new();
        for r in &self.records {
            text.push_str(&serde_json::to_string(r).expect("records serialise"));
            text.push('\n');
        }
        super::write_atomic(&self.path, text.as_bytes())
    }

    /// Drops records past `step` (a resumed run repeats nothing).
    pub fn truncate_after(&mut self, step: usize) -> Result<(), TrainError> {
        self.records.retain(|r| r.step <= step);
        self.rewrite()
    }

    pub fn write(&mut self, r: &Record) -> Result<(), TrainError> {
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(&self.path)
            .map_err(|err| TrainError::Io { path: self.path.display().to_string(), err })?;
        let line = serde_json::to_string(r).expect("records serialise");
        writeln!(f, "{line}").map_err(|err| TrainError::Io { path: self.path.display().to_string(), err })?;
        self.records.push(r.clone());
        Ok(())
    }

    pub fn records(&self) -> &[Record] {
        &self.records
    }

    pub fn last(&self) -> Option<&Record> {
        self.records.last()
    }

    /// Writes the loss curves to `dir/loss.svg`.
    pub fn plot(&self, dir: &Path) -> Result<(), TrainError> {
        let path = dir.join(PLOT_FILE);
        plot_losses(&path, &self.records).map_err(|e| TrainError::Io { path: path.display().to_string(), err: std::io::Error::other(e) })
    }
}

/// One curve of [`plot_losses`]: its name, colour and the value it reads from a record.
type Series = (&'static str, RGBColor, fn(&Record) -> Option<f64>);

/// Loss curves (log scale) of a run.
pub fn plot_losses(path: &Path, records: &[Record]) -> Result<(), String> {
    let root = SVGBackend::new(path, (800, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let series: [Series; 4] = [
        ("total", BLACK, |r| Some(r.total)),
        ("action (L1)", RGBColor(45, 98, 214), |r| Some(r.action)),
        ("structure (eq. 7)", RGBColor(214, 48, 49), |r| r.structure),
        ("subprompt", RGBColor(46, 160, 67), |r| r.subprompt),
    ];
    let max_step = records.iter().map(|r| r.step).max().unwrap_or(1).max(1) as f64;
    let vals: Vec<f64> = records.iter().flat_map(|r| series.iter().filter_map(move |s| (s.2)(r))).filter(|v| *v > 0.0).collect();
    let lo = vals.iter().copied().fold(f64::INFINITY, f64::min).min(1.0) * 0.8;
    let hi = vals.iter().copied().fold(0.0, f64::max).max(lo * 10.0) * 1.2;
    let mut chart = ChartBuilder::on(&root)
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .caption("training losses", ("sans-serif", 18))
        .build_cartesian_2d(0f64..max_step, (lo..hi).log_scale())
        .map_err(|e| e.to_string())?;
    chart.configure_mesh().x_desc("step").y_desc("loss").draw().map_err(|e| e.to_string())?;
    for (name, colour, get) in series {
        let pts: Vec<(f64, f64)> = records.iter().filter_map(|r| get(r).map(|v| (r.step as f64, v.max(lo)))).collect();
        if pts.is_empty() {
            continue;
        }
        chart
            .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
    }
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE).draw().map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}
