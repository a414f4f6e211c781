//! Wrappers are `Env`s around an `Env`, each changing one thing: [`TimeLimit`] emits
//! `truncated`, [`OrderEnforcing`] rejects `step` before `reset` or after the end.

use crate::{Action, BoxSpace, Env, EnvError, RgbFrame, Space, Step};

/// Cuts episodes at `max_steps` agent steps by setting `truncated` (never `terminated`).
#[derive(Debug)]
pub struct TimeLimit<E> {
    inner: E,
    max_steps: usize,
    elapsed: usize,
}

impl<E: Env> TimeLimit<E> {
    /// Wraps `inner` with a limit of `max_steps` (> 0).
    ///
    /// # Panics
    /// If `max_steps == 0`.
    pub fn new(inner: E, max_steps: usize) -> Self {
        assert!(max_steps > 0, "TimeLimit: max_steps must be > 0");
        Self {
            inner,
            max_steps,
            elapsed: 0,
        }
    }

    /// Steps taken in the current episode.
    pub fn elapsed(&self) -> usize {
        self.elapsed
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.inner
    }
}

impl<E: Env> Env for TimeLimit<E> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn observation_space(&self) -> &BoxSpace {
        self.inner.observation_space()
    }
    fn action_space(&self) -> &Space {
        self.inner.action_space()
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.elapsed = 0;
        self.inner.reset(seed)
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let mut step = self.inner.step(action)?;
        self.elapsed += 1;
        if self.elapsed >= self.max_steps && !step.terminated {
            step.truncated = true;
        }
        Ok(step)
    }
    fn render(&self) -> RgbFrame {
        self.inner.render()
    }
}

/// Panics with a clear message on `step` before the first `reset` or after an episode ended
/// without a new `reset` (programmer errors that otherwise give silently wrong data).
#[derive(Debug)]
pub struct OrderEnforcing<E> {
    inner: E,
    running: bool,
}

impl<E: Env> OrderEnforcing<E> {
    /// Wraps `inner`.
    pub fn new(inner: E) -> Self {
        Self {
            inner,
            running: false,
        }
    }
}

impl<E: Env> Env for OrderEnforcing<E> {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn observation_space(&self) -> &BoxSpace {
        self.inner.observation_space()
    }
    fn action_space(&self) -> &Space {
        self.inner.action_space()
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.running = true;
        self.inner.reset(seed)
    }
    /// # Panics
    /// Before `reset`, or after a step that ended the episode.
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        assert!(
            self.running,
            "env `{}`: step() called before reset() or after the episode ended",
            self.inner.id()
        );
        let step = self.inner.step(action)?;
        if step.done() {
            self.running = false;
        }
        Ok(step)
    }
    fn render(&self) -> RgbFrame {
        self.inner.render()
    }
}
