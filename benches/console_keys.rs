//! Key-to-screen time of the console (issue 12 point 6): how long the UI thread is busy between
//! a key and the next drawn screen, for the keys that talk to devices (open the calibration
//! wizard, its steps, Esc out of it, a profile apply, a preset save, a reconnect) and for the
//! ticks while the wizard measures. A bench binary, not a test: the figures are wall time on a
//! shared machine. `cargo bench --profile test --bench console_keys`
//! (`BRUSHCAM_BENCH_MODEL=webcam` for the 320x240 camera; the default is the FO323C).
//!
//! Each sample is one UI-thread iteration as `console::run` does it: the key (if any), the
//! tick, and a full draw of the screen into a buffer: how long the screen could not be redrawn.
//! The device work behind each key runs on the device worker meanwhile; its length is listed
//! apart (from the key until the job's outcome is on the screen).

use std::time::{Duration, Instant};

use brushcam::console::app::{App, AppOptions};
use brushcam::console::color::ColorMode;
use brushcam::console::devices::{MockModel, Rig, RigOptions};
use brushcam::console::logging::LogBuffer;
use brushcam::console::ui::Ui;
use brushcam::mosaic::EngineConfig;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;

const SCREEN: Rect = Rect {
    x: 0,
    y: 0,
    width: 160,
    height: 48,
};

struct Harness {
    app: App,
    ui: Ui,
    samples: Vec<(&'static str, Duration)>,
    /// Per device key: from the key until its device job was done and shown.
    device_time: Vec<(&'static str, Duration)>,
}

impl Harness {
    /// One UI iteration: the key, the tick, the draw; timed as one.
    fn step(&mut self, what: &'static str, key: Option<KeyCode>) -> Duration {
        let t = Instant::now();
        if let Some(k) = key {
            self.app.handle_key(KeyEvent::new(k, KeyModifiers::NONE));
        }
        self.app.tick(Instant::now());
        let mut buf = Buffer::empty(SCREEN);
        self.ui.draw(&mut self.app, SCREEN, &mut buf);
        let dt = t.elapsed();
        self.samples.push((what, dt));
        dt
    }

    fn screen(&mut self) -> String {
        let mut buf = Buffer::empty(SCREEN);
        self.ui.draw(&mut self.app, SCREEN, &mut buf);
        let mut s = String::new();
        for y in 0..SCREEN.height {
            for x in 0..SCREEN.width {
                s.push_str(buf[(x, y)].symbol());
            }
            s.push('\n');
        }
        s
    }

    /// A key, then UI iterations at the console's frame period until the devices are home:
    /// records the key's UI time, each iteration's, and how long the devices worked for it.
    fn key(&mut self, what: &'static str, key: KeyCode) {
        let t = Instant::now();
        self.step(what, Some(key));
        while self.app.device_busy().is_some() {
            std::thread::sleep(brushcam::console::run::FRAME_PERIOD);
            self.step("tick while the devices work", None);
        }
        self.device_time.push((what, t.elapsed()));
    }

    /// Iterates (ticks at the console's frame period) until the screen shows `text`.
    fn until(&mut self, what: &'static str, text: &str, limit: usize) -> bool {
        for _ in 0..limit {
            self.step(what, None);
            if self.screen().contains(text) {
                return true;
            }
            std::thread::sleep(brushcam::console::run::FRAME_PERIOD);
        }
        false
    }
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    if sorted.is_empty() {
        return Duration::ZERO;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

fn main() {
    let model = match std::env::var("BRUSHCAM_BENCH_MODEL").as_deref() {
        Ok("webcam") => MockModel::Webcam,
        _ => MockModel::Fo323c,
    };
    let dir = tempfile::tempdir().expect("temporary folder");
    let rig = Rig::simulated(&RigOptions {
        model,
        seed: 3,
        paced: true,
        profiles: None,
        scripted: false,
        ..RigOptions::default()
    })
    .expect("simulated rig");
    let mut app = App::new(
        rig,
        AppOptions {
            sessions: dir.path().join("sessions"),
            engine: EngineConfig::default(),
            color_mode: ColorMode::TrueColor,
            calibration: Some(dir.path().join("profiles")),
        },
        LogBuffer::new(),
    );
    app.start_engine().expect("engine");
    let mut h = Harness {
        app,
        ui: Ui::new(),
        samples: Vec::new(),
        device_time: Vec::new(),
    };
    for _ in 0..30 {
        h.step("idle", None);
        std::thread::sleep(brushcam::console::run::FRAME_PERIOD);
    }
    h.key("key: Right on the camera panel", KeyCode::Right);
    h.key("key: w (save preset)", KeyCode::Char('w'));
    h.key("key: x (reconnect)", KeyCode::Char('x'));
    h.step("key: c (open the wizard)", Some(KeyCode::Char('c')));
    // Through the manual set-up prompts, then three measured steps, then Esc.
    let mut accepted = 0;
    for _ in 0..4000 {
        let text = h.screen();
        if text.contains("Enter when done") || text.contains("Enter done") {
            h.step("key: Enter (manual step done)", Some(KeyCode::Enter));
        } else if text.contains("Enter accept") && text.contains("result") {
            h.step("key: Enter (accept a step)", Some(KeyCode::Enter));
            accepted += 1;
            if accepted == 3 {
                break;
            }
        } else {
            h.step("tick while the wizard measures", None);
            std::thread::sleep(brushcam::console::run::FRAME_PERIOD);
        }
    }
    h.key("key: Esc (leave the wizard, restore)", KeyCode::Esc);
    h.until("tick after the wizard", "preview", 30);
    h.key("key: P (settings picker)", KeyCode::Char('P'));
    h.key("key: Enter (apply the first item)", KeyCode::Enter);
    for _ in 0..30 {
        h.step("idle after", None);
        std::thread::sleep(brushcam::console::run::FRAME_PERIOD);
    }
    h.app.shutdown();

    println!(
        "console key-to-screen ({model:?}, {}x{} screen), {accepted} wizard steps accepted",
        SCREEN.width, SCREEN.height
    );
    println!(
        "{:<44} {:>6} {:>9} {:>9} {:>9}",
        "what", "n", "p50 ms", "p99 ms", "max ms"
    );
    let mut kinds: Vec<&'static str> = Vec::new();
    for (w, _) in &h.samples {
        if !kinds.contains(w) {
            kinds.push(w);
        }
    }
    for k in kinds {
        let mut d: Vec<Duration> = h
            .samples
            .iter()
            .filter(|(w, _)| *w == k)
            .map(|(_, d)| *d)
            .collect();
        d.sort();
        let ms = |x: Duration| x.as_secs_f64() * 1e3;
        println!(
            "{:<44} {:>6} {:>9.1} {:>9.1} {:>9.1}",
            k,
            d.len(),
            ms(percentile(&d, 0.5)),
            ms(percentile(&d, 0.99)),
            ms(*d.last().unwrap_or(&Duration::ZERO))
        );
    }
    println!();
    println!(
        "{:<44} {:>9}",
        "device work behind a key (screen kept drawing)", "ms"
    );
    for (w, d) in &h.device_time {
        println!("{:<44} {:>9.1}", w, d.as_secs_f64() * 1e3);
    }
}
