//! `brushcam light`: identify, status, set and switch off the LED power controller, on a serial port
//! or the simulated controller.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use brushcam::device::light::{
    LightConfig, LightController, MockLightController, Segment, SerialLightController,
};

#[derive(clap::Args)]
pub struct LightArgs {
    #[command(subcommand)]
    action: Action,
    /// Serial device of the controller (overrides the configuration's port).
    #[arg(long, global = true, conflicts_with = "mock", value_name = "DEV")]
    port: Option<String>,
    /// Use the simulated controller.
    #[arg(long, global = true)]
    mock: bool,
    /// Device configuration file with a [light] table (e.g. configs/devices/mock.toml).
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<PathBuf>,
}

#[derive(clap::Subcommand)]
enum Action {
    /// Model, firmware and protocol version, channels, steps, maximum levels.
    Identify,
    /// Level, measured current and fault of every segment; watchdog and strobe flags.
    Status,
    /// Set one segment (north, east, south, west, ring) to a level (0 = off).
    Set { segment: Segment, level: u8 },
    /// Switch every channel off.
    AllOff,
}

pub fn run(args: LightArgs) -> anyhow::Result<ExitCode> {
    let mut config = match &args.config {
        Some(path) => LightConfig::from_file(path)?,
        None => LightConfig::default(),
    };
    if let Some(port) = &args.port {
        config.port.clone_from(port);
    }
    let mut controller: Box<dyn LightController> = if args.mock || config.is_mock() {
        Box::new(MockLightController::from_config(&config))
    } else {
        Box::new(SerialLightController::open(&config)?)
    };
    let port = if args.mock {
        "mock"
    } else {
        config.port.as_str()
    };
    let map = controller.segments();
    match args.action {
        Action::Identify => {
            let id = controller
                .identify()
                .with_context(|| format!("identify on {port}"))?;
            let [a, b, c] = id.firmware;
            println!("model     {}", id.model());
            println!("firmware  {a}.{b}.{c}");
            println!("protocol  {}", id.protocol);
            println!("channels  {}", id.channels());
            println!(
                "steps     {} (levels 0..={})",
                id.steps,
                id.steps.saturating_sub(1)
            );
            for (ch, max) in id.max.as_slice().iter().enumerate() {
                let seg = map.segment(ch as u8).map_or("-", |s| s.name());
                println!("channel {ch}  {seg:<6} max {max}");
            }
        }
        Action::Status => {
            let s = controller
                .status()
                .with_context(|| format!("status on {port}"))?;
            println!("channel  segment  level  current  fault");
            for (ch, c) in s.channels().iter().enumerate() {
                let seg = map.segment(ch as u8).map_or("-", |s| s.name());
                println!(
                    "{ch:>7}  {seg:<7}  {:>5}  {:>5} mA  {:?}",
                    c.level, c.current_ma, c.fault
                );
            }
            println!(
                "watchdog {}{}, strobe {}, frames rejected by the device {}",
                if s.flags & firmware_protocol::Status::WATCHDOG_ENABLED != 0 {
                    "armed"
                } else {
                    "off"
                },
                if s.watchdog_tripped() {
                    " (TRIPPED: lights at safe levels)"
                } else {
                    ""
                },
                if s.strobe_armed() {
                    format!("armed, next pattern {}", s.strobe_next)
                } else {
                    "off".into()
                },
                s.rx_errors
            );
        }
        Action::Set { segment, level } => {
            controller
                .set(segment, level)
                .with_context(|| format!("set {segment} to {level} on {port}"))?;
            println!(
                "{segment} (channel {}) set to {level}",
                map.channel(segment)
            );
        }
        Action::AllOff => {
            controller
                .all_off()
                .with_context(|| format!("all off on {port}"))?;
            println!("all channels off");
        }
    }
    Ok(ExitCode::SUCCESS)
}
