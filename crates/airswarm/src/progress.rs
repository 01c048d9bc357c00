//! How long work shows its progress on the terminal.

use indicatif::{ProgressBar, ProgressStyle};

/// A session's progress on the terminal: a bar named for its step, notes printed above it.
pub struct Bar {
    bar: ProgressBar,
    step: std::sync::Mutex<String>,
}

impl Bar {
    /// A bar that shows nothing until a step starts; `step` names the first.
    pub fn new(step: &str) -> Bar {
        Bar {
            bar: ProgressBar::hidden(),
            step: std::sync::Mutex::new(step.to_string()),
        }
    }
}

impl mapping::session::SessionProgress for Bar {
    fn start(&self, frames: Option<u64>) {
        let step = self.step.lock().map(|s| s.clone()).unwrap_or_default();
        let template = match frames {
            Some(_) => format!("{step} {{bar:30}} {{pos}}/{{len}} {{msg}}"),
            None => format!("{step} live {{spinner}} {{pos}} frames {{msg}}"),
        };
        self.bar.reset();
        self.bar.set_message("");
        self.bar
            .set_draw_target(indicatif::ProgressDrawTarget::stderr());
        self.bar.set_length(frames.unwrap_or(0));
        if let Ok(style) = ProgressStyle::with_template(&template) {
            self.bar.set_style(style);
        }
    }
    fn frame(&self, status: Option<String>) {
        if let Some(s) = status {
            self.bar.set_message(s);
        }
        self.bar.inc(1);
    }
    fn note(&self, line: String) {
        self.bar.suspend(|| eprintln!("{line}"));
    }
    fn finishing(&self, what: &str) {
        self.bar.set_message(what.to_string());
        if let Ok(mut s) = self.step.lock() {
            *s = what.to_string();
        }
    }
    fn done(&self) {
        self.bar.finish_and_clear();
    }
}

/// A bar of `len` steps named `what`.
pub fn counter(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len).with_message(what.to_string());
    if let Ok(style) = ProgressStyle::with_template("{msg} {bar:40} {pos}/{len}") {
        bar.set_style(style);
    }
    bar
}
