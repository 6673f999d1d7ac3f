//! The training loop (docs/architecture.md §4): clips of L pairs batched through the per-pair
//! network, the clip-window optimizer over each clip's prefix windows, the learnable-weight loss,
//! one Adam step per batch of clips, the learning rate decayed per epoch, validation with the real
//! metric, the best checkpoint chosen on validation.
//!
//! Reproducibility: parameters come from the device RNG seeded with `seed`; the clip order of epoch
//! e and every augmentation draw of clip i come from ChaCha streams of `(seed, e)` and
//! `(seed, e, i)`, so a resumed run replays exactly what an uninterrupted one does.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::optim::ModuleOptimizer;
use burn::prelude::Device;
use rayon::prelude::*;
use ronet_data::samples::{ClipSample, clip_rng, epoch_order, weighted_epoch_order};
use ronet_eval::learned::Learned;
use ronet_eval::{Odometer, evaluate};
use ronet_model::PairBatch;
use ronet_model::loss::PoseTargets;
use ronet_model::training::{StepLoss, Trainee, authors_clip_steps, optimizer_step};

use crate::config::{TrainConfig, TrainingLoop};
use crate::error::{Result, TrainError};
use crate::progress::{Bars, bars, peak_rss_mib};
pub use crate::resume::TrainOptions;
use crate::resume::open_run;
use crate::run_dir::{Best, EpochRow, RunDir, RunLock, TrainState};
use crate::setup::{Plan, Setup, init_compatible, levels, setup};

/// What a finished (or time-bounded) run produced.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub run_dir: PathBuf,
    pub state: TrainState,
    /// Peak resident memory of the process, where the OS reports it.
    pub peak_rss_mib: Option<f64>,
}

/// Trains as configured; see the module docs. With `resume`, continues from `run_dir/last/`.
pub fn train(config: &TrainConfig, config_path: &Path, options: &TrainOptions) -> Result<Outcome> {
    let mut started = false;
    let result = train_run(config, config_path, options, &mut started);
    if let (Err(error), true) = (&result, started) {
        // Every error after the run began ends in its log too (a failed write of the log itself
        // has already been reported by the error).
        let _ = RunDir::new(&options.run_dir).log(&format!("error: {error}"));
    }
    result
}

/// [`train`]; sets `started` once the run directory is this process's (created and locked). The
/// phases read like the pipeline: open the run, initialise or resume, log the plan, the epochs
/// (steps, then the epoch's end), finish.
fn train_run(
    config: &TrainConfig,
    config_path: &Path,
    options: &TrainOptions,
    started: &mut bool,
) -> Result<Outcome> {
    let (run, lock, mut state, resume_from) = open_run(config, config_path, options)?;
    let device = options.backend.device()?.autodiff();
    let mut setup = setup(config, config_path)?;
    // The warm start is read and checked before the run directory is created: an incompatible
    // checkpoint leaves nothing behind.
    let init = match (&resume_from, &config.training.init_from) {
        (None, Some(ckpt)) => {
            let trainee = ronet_model::checkpoint::load_trainee(ckpt, &device)?;
            setup.model_config =
                init_compatible(ckpt, trainee.network.config(), &setup.model_config)?;
            Some(trainee)
        }
        _ => None,
    };
    if resume_from.is_none() {
        state.pairs_seen = config.training.init_pairs_seen;
    }
    run.create()?;
    let lock = match lock {
        Some(lock) => lock,
        None => run.lock()?,
    };
    *started = true;
    run.write_config(config, config_path)?;
    state.config_crc32 = Some(crate::run_dir::config_crc32(config));

    device.seed(config.seed);
    let (trainee, optim) = match (&resume_from, init) {
        (Some(dir), _) => run.read_last(dir, &device, config.optimizer())?,
        (None, Some(trainee)) => (trainee, config.optimizer()),
        (None, None) => (
            Trainee::new(setup.model_config.init(&device), &device),
            config.optimizer(),
        ),
    };
    if trainee.network.config() != &setup.model_config {
        return Err(TrainError::ResumeConfigMismatch {
            run_dir: run.path.clone(),
            config: config_path.into(),
            key: "model".into(),
        });
    }
    let plan = Plan::new(config, setup.clips.len());
    let mut training = Training {
        config,
        options,
        progress: bars(options.progress, config.training.epochs),
        setup,
        run,
        _lock: lock,
        device,
        trainee,
        optim,
        state,
        plan,
        steps_this_call: 0,
    };
    training.log_start(resume_from.is_some())?;
    training.write_levels()?;
    while training.state.epoch < config.training.epochs && !training.state.stopped_by_time {
        if let Some(outcome) = training.run_epoch()? {
            return Ok(outcome);
        }
    }
    training.finish()
}

/// A run in progress: what the phases read and advance.
struct Training<'a> {
    config: &'a TrainConfig,
    options: &'a TrainOptions,
    setup: Setup,
    run: RunDir,
    _lock: RunLock,
    device: Device,
    trainee: Trainee,
    optim: ModuleOptimizer,
    state: TrainState,
    plan: Plan,
    progress: Bars,
    steps_this_call: usize,
}

/// What one optimizer step measured.
struct StepRecord {
    lr: f64,
    pairs: usize,
    loss: f32,
    loss_t: f32,
    loss_q: f32,
    data_seconds: f64,
    seconds: f64,
}

impl Training<'_> {
    /// The start line, the notes of the data's cuts, the plan and the input scaling, to the log and
    /// the terminal.
    fn log_start(&self, resumed: bool) -> Result<()> {
        let (t, setup, state) = (&self.config.training, &self.setup, &self.state);
        let started_line = format!(
            "{} run: {} train clips of {} pairs from {} sequences, {} validation sequences, batch {} clips, epochs {}, backend {:?}{}",
            if resumed { "resumed" } else { "started" },
            setup.clips.len(),
            t.clip_len,
            setup.train.sequences.len(),
            setup.validation.sequences.len(),
            t.batch_clips,
            t.epochs,
            self.options.backend,
            if resumed {
                format!(
                    " at epoch {}, step {}",
                    state.epoch + 1,
                    state.step_in_epoch
                )
            } else {
                String::new()
            }
        );
        self.run.log(&started_line)?;
        for cut in &setup.cuts {
            self.run.log(&format!("note: {cut}"))?;
        }
        if let (false, Some(ckpt)) = (resumed, &t.init_from) {
            self.run.log(&format!(
                "weights from {} ({} training pairs seen before), a fresh optimizer and schedule",
                ckpt.display(),
                t.init_pairs_seen
            ))?;
        }
        let plan_line = self.plan.line(self.config);
        self.run.log(&plan_line)?;
        if let Some(scaling) = &setup.model_config.feature_scaling {
            let fields: Vec<String> = setup
                .model_config
                .features
                .iter()
                .zip(scaling)
                .map(|(f, s)| format!("({} - {:.4}) / {:.4}", f.name(), s.shift, s.scale))
                .collect();
            self.run.log(&format!(
                "input features scaled with the training split's statistics: {}",
                fields.join(", ")
            ))?;
        }
        let _ = self.progress.multi.println(&started_line);
        let _ = self.progress.multi.println(&plan_line);
        self.progress.epoch.set_position(state.epoch as u64);
        Ok(())
    }

    /// The steps left of the current epoch, then its end. `Some` when `stop_after_steps` ended the
    /// invocation mid-epoch.
    fn run_epoch(&mut self) -> Result<Option<Outcome>> {
        let (config, t) = (self.config, &self.config.training);
        let epoch = self.state.epoch;
        let steps_per_epoch = self.plan.steps_per_epoch;
        let mut lr = config.learning_rate(epoch, self.state.global_step, steps_per_epoch);
        let order = match &self.setup.clip_weights {
            Some(weights) => weighted_epoch_order(weights, config.seed, epoch as u64),
            None => epoch_order(self.setup.clips.len(), config.seed, epoch as u64),
        };
        let step_bar = &self.progress.step;
        step_bar.set_length(steps_per_epoch as u64);
        step_bar.set_position(self.state.step_in_epoch as u64);
        let epoch_started = Instant::now();
        let budget_s = t.max_minutes * 60.0;
        while self.state.step_in_epoch < steps_per_epoch {
            let step = self.train_step(&order)?;
            lr = step.lr;
            self.record(&step);
            if budget_s > 0.0 && self.state.train_seconds >= budget_s {
                self.state.stopped_by_time = true;
                break;
            }
            if self.options.stop_after_steps == Some(self.steps_this_call) {
                return Ok(Some(Outcome {
                    run_dir: self.run.path.clone(),
                    state: self.state.clone(),
                    peak_rss_mib: peak_rss_mib(),
                }));
            }
            if t.checkpoint_every_steps > 0
                && self
                    .state
                    .global_step
                    .is_multiple_of(t.checkpoint_every_steps)
                && self.state.step_in_epoch < steps_per_epoch
            {
                self.run
                    .write_last(&self.trainee, &self.optim, &self.state)?;
            }
        }
        self.end_epoch(lr, epoch_started)?;
        Ok(None)
    }

    /// One optimizer step on the next `batch_clips` clips of the epoch's `order`.
    fn train_step(&mut self, order: &[usize]) -> Result<StepRecord> {
        let (config, t, setup) = (self.config, &self.config.training, &self.setup);
        let (epoch, step) = (self.state.epoch, self.state.step_in_epoch);
        let lr = config.learning_rate(epoch, self.state.global_step, self.plan.steps_per_epoch);
        let started = Instant::now();
        let chosen = &order[step * t.batch_clips..((step + 1) * t.batch_clips).min(order.len())];
        let clips: Vec<ClipSample> = chosen
            .par_iter()
            .map(|&i| {
                let mut rng = clip_rng(config.seed, epoch as u64, i as u64);
                setup.train.clip(&setup.clips[i], &config.augment, &mut rng)
            })
            .collect::<ronet_data::Result<_>>()?;
        let pairs: Vec<_> = clips.iter().flat_map(|c| &c.pairs).collect();
        let batch =
            PairBatch::from_samples(pairs.iter().copied(), &setup.model_config, &self.device)?;
        let poses: Vec<_> = pairs.iter().map(|p| p.target_from_source).collect();
        let targets = PoseTargets::from_poses(&poses, &self.device);
        let data_seconds = started.elapsed().as_secs_f64();

        let non_finite = |value: f32| TrainError::NonFiniteLoss {
            value,
            epoch: epoch + 1,
            step: step + 1,
            kept: self.run.last_complete(),
        };
        let loss = match t.training_loop {
            TrainingLoop::ClipWindow => {
                let output = self.trainee.network.forward_clips(&batch, t.clip_len);
                let parts = self
                    .trainee
                    .loss_weights
                    .loss(&output, &targets, t.translation_norm);
                let loss = StepLoss::of(&parts);
                if !loss.total.is_finite() {
                    return Err(non_finite(loss.total));
                }
                self.trainee = optimizer_step(self.trainee.clone(), &mut self.optim, lr, &parts);
                loss
            }
            TrainingLoop::Authors => {
                let (trainee, losses) = authors_clip_steps(
                    self.trainee.clone(),
                    &mut self.optim,
                    lr,
                    &batch,
                    &targets,
                    t.clip_len,
                    t.translation_norm,
                )
                .map_err(|e| non_finite(e.loss))?;
                self.trainee = trainee;
                StepLoss::mean(&losses)
            }
        };
        Ok(StepRecord {
            lr,
            pairs: pairs.len(),
            loss: loss.total,
            loss_t: loss.translation,
            loss_q: loss.rotation,
            data_seconds,
            seconds: started.elapsed().as_secs_f64(),
        })
    }

    /// Adds a step to the epoch's sums and the state, and shows it.
    fn record(&mut self, step: &StepRecord) {
        let (t, state) = (&self.config.training, &mut self.state);
        let sums = &mut state.running;
        sums.steps += 1;
        sums.pairs += step.pairs;
        state.pairs_seen += step.pairs;
        sums.loss += f64::from(step.loss);
        sums.translation += f64::from(step.loss_t);
        sums.rotation += f64::from(step.loss_q);
        sums.data_seconds += step.data_seconds;
        sums.model_seconds += step.seconds - step.data_seconds;
        state.train_seconds += step.seconds;
        state.step_in_epoch += 1;
        state.global_step += 1;
        self.steps_this_call += 1;
        let step_bar = &self.progress.step;
        step_bar.set_position(state.step_in_epoch as u64);
        step_bar.set_message(format!(
            "loss {:.4} (mean {:.4}) lr {:.2e} {:.2} pairs/s",
            step.loss,
            sums.loss / sums.steps as f64,
            step.lr,
            sums.pairs as f64 / (sums.data_seconds + sums.model_seconds)
        ));
        let steps_per_epoch = self.plan.steps_per_epoch;
        if !self.options.progress
            && state
                .step_in_epoch
                .is_multiple_of(steps_per_epoch.div_ceil(10))
        {
            eprintln!(
                "epoch {}/{} step {}/{}: {}",
                state.epoch + 1,
                t.epochs,
                state.step_in_epoch,
                steps_per_epoch,
                step_bar.message()
            );
        }
    }

    /// The classical levels of the validation and fit sequences, to `levels.csv` and the log.
    fn write_levels(&self) -> Result<()> {
        let started = Instant::now();
        let (levels, skipped) = levels(&self.setup, self.config)?;
        self.run.write_levels(&levels)?;
        let scores: Vec<String> = levels
            .iter()
            .map(|l| format!("{} {} {:.4} / {:.4}", l.method, l.set, l.t_rel, l.r_rel))
            .collect();
        self.run.log(&format!(
            "levels (t_rel / r_rel, {:.1} s): {}{}",
            started.elapsed().as_secs_f64(),
            scores.join(", "),
            if skipped.is_empty() {
                String::new()
            } else {
                format!("; left out, the data has no v_r: {}", skipped.join(", "))
            }
        ))
    }

    /// The streaming odometer over the validation sequences, scored with the run's protocol.
    fn validate(&self) -> Result<Best> {
        let (t_rel, r_rel) = self.score(&self.setup.validation)?.ok_or_else(|| {
            TrainError::NoValidationSegments {
                sequences: names(&self.setup.validation),
            }
        })?;
        Ok(Best {
            epoch: self.state.epoch + 1,
            t_rel,
            r_rel,
        })
    }

    /// Mean t_rel and r_rel of the model (inference mode) over `data`; `None` when no segment fits.
    fn score(&self, data: &ronet_data::Dataset) -> Result<Option<(f64, f64)>> {
        if data.sequences.is_empty() {
            return Ok(None);
        }
        let learned = Learned::new(
            self.trainee.network.clone(),
            &self.device,
            data.preprocess.clone(),
            self.config.validation.batch_pairs,
        );
        let crop = data.preprocess.crop_config();
        let (rows, _) = evaluate(
            &mut [Box::new(learned) as Box<dyn Odometer>],
            &data.sequences,
            &crop,
            &self.setup.protocol,
        )?;
        let mean = &rows[0].report.mean;
        Ok(mean.t_rel.zip(mean.r_rel))
    }

    /// The end of an epoch (or of the time budget): validate, record, checkpoint, log.
    fn end_epoch(&mut self, lr: f64, epoch_started: Instant) -> Result<()> {
        let (config, t) = (self.config, &self.config.training);
        let epoch = self.state.epoch;
        let last_epoch = epoch + 1 == t.epochs || self.state.stopped_by_time;
        let evaluated = Instant::now();
        let validates = (epoch + 1).is_multiple_of(config.validation.every_epochs) || last_epoch;
        let validation = validates.then(|| self.validate()).transpose()?;
        let fit = if validates {
            self.score(&self.setup.fit)?
        } else {
            None
        };
        let eval_seconds = evaluated.elapsed().as_secs_f64();
        let state = &mut self.state;
        let sums = std::mem::take(&mut state.running);
        let (w_t, w_q) = self.trainee.loss_weight_values();
        let steps = sums.steps.max(1) as f64;
        let busy = (sums.data_seconds + sums.model_seconds).max(1e-9);
        let row = EpochRow {
            epoch: epoch + 1,
            step: state.global_step,
            pairs: state.pairs_seen,
            loss: sums.loss / steps,
            loss_t: sums.translation / steps,
            loss_q: sums.rotation / steps,
            lr,
            w_t: f64::from(w_t),
            w_q: f64::from(w_q),
            val_t_rel: validation.as_ref().map(|b| b.t_rel),
            val_r_rel: validation.as_ref().map(|b| b.r_rel),
            fit_t_rel: fit.map(|f| f.0),
            fit_r_rel: fit.map(|f| f.1),
            pairs_per_s: sums.pairs as f64 / busy,
            data_fraction: sums.data_seconds / busy,
            eval_seconds,
            seconds: epoch_started.elapsed().as_secs_f64(),
        };
        let improved = match (&validation, &state.best) {
            (Some(v), Some(best)) => v.score() < best.score(),
            (Some(_), None) => true,
            _ => false,
        };
        if improved {
            self.run.write_best(&self.trainee)?;
            state.best = validation.clone();
        }
        let line = format!(
            "epoch {}/{}: loss {:.4} (t {:.4}, q {:.4}), lr {:.2e}, w_t {:.3}, w_q {:.3}, {:.2} pairs/s, data {:.1} %{}{}",
            epoch + 1,
            t.epochs,
            row.loss,
            row.loss_t,
            row.loss_q,
            lr,
            w_t,
            w_q,
            row.pairs_per_s,
            100.0 * row.data_fraction,
            validation
                .as_ref()
                .map(|v| format!(", val t_rel {:.4} m/m, r_rel {:.4} deg/m", v.t_rel, v.r_rel))
                .unwrap_or_default()
                + &fit
                    .map(|(t, r)| format!(", fit {t:.4} / {r:.4}"))
                    .unwrap_or_default(),
            if improved { " (best)" } else { "" }
        );
        state.history.push(row);
        state.epoch += 1;
        state.step_in_epoch = 0;
        self.run.write_last(&self.trainee, &self.optim, state)?;
        self.run.write_metrics(&state.history)?;
        if validates {
            crate::curves::write_run(&self.run)?;
        }
        self.run.log(&line)?;
        let Bars {
            multi,
            epoch: epoch_bar,
            ..
        } = &self.progress;
        let _ = multi.println(&line);
        epoch_bar.set_position(state.epoch as u64);
        if state.stopped_by_time {
            let line = format!(
                "stopped after {:.1} min of training (training.max_minutes = {})",
                state.train_seconds / 60.0,
                t.max_minutes
            );
            self.run.log(&line)?;
            let _ = multi.println(&line);
        }
        Ok(())
    }

    /// The summary line, and what the run produced.
    fn finish(self) -> Result<Outcome> {
        let Bars {
            multi,
            epoch: epoch_bar,
            step: step_bar,
        } = &self.progress;
        step_bar.finish_and_clear();
        epoch_bar.finish();
        let (state, run) = (self.state, self.run);
        let peak = peak_rss_mib();
        let summary = format!(
            "done: {} epochs, {} steps, {:.1} min of training, summed lr {:.4}; best {}; peak memory {}",
            state.history.len(),
            state.global_step,
            state.train_seconds / 60.0,
            self.config
                .summed_learning_rate(state.global_step, self.plan.steps_per_epoch),
            state
                .best
                .as_ref()
                .map(|b| format!(
                    "epoch {} (val t_rel {:.4} m/m, r_rel {:.4} deg/m) in {}",
                    b.epoch,
                    b.t_rel,
                    b.r_rel,
                    run.best().display()
                ))
                .unwrap_or_else(|| "none".into()),
            peak.map(|m| format!("{m:.0} MiB"))
                .unwrap_or_else(|| "n/a".into())
        );
        run.log(&summary)?;
        let _ = multi.println(&summary);
        Ok(Outcome {
            run_dir: run.path.clone(),
            state,
            peak_rss_mib: peak,
        })
    }
}

/// The sequence names of `data`, comma-separated.
fn names(data: &ronet_data::Dataset) -> String {
    data.sequences
        .iter()
        .map(|s| s.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}
