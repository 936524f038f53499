//! Device jobs: every device call of the console runs on a worker thread with the rig lent to it
//! ([`Lender`]), so that drawing never waits on a device (a profile apply on the FO323C takes
//! seconds: `cargo bench --profile test --bench console_keys`). A job returns its continuation,
//! which runs on the UI thread when the devices are home again (in `tick`); keys pressed
//! meanwhile wait, in order, and then act on the devices as they are.

use crate::device::light::{LightController, LightError};
use crate::scanner::lend::JobResult;

use super::super::devices::Rig;
use super::{App, KEY_QUEUE};

/// What a device job leaves for the UI thread: messages, panel refreshes, the engine's gain map.
pub type Done = Box<dyn FnOnce(&mut App) + Send>;

/// A device job: runs with the devices on the worker thread.
pub type DeviceJob = Box<dyn FnOnce(&mut Rig) -> Done + Send>;

impl App {
    /// Queues `job` for the devices (after any queued before it) and starts it if they are home.
    pub fn device(&mut self, name: &str, job: DeviceJob) {
        self.jobs.push_back((name.to_string(), job));
        self.start_jobs();
    }

    /// The name of the device job out, if one is (the bar says the devices are busy).
    pub fn device_busy(&self) -> Option<&str> {
        self.rig.busy()
    }

    /// Lends the devices to the queued jobs, all of them as one job, if they are home.
    pub(super) fn start_jobs(&mut self) {
        if self.rig.busy().is_some() || self.jobs.is_empty() {
            return;
        }
        let batch: Vec<(String, DeviceJob)> = self.jobs.drain(..).collect();
        let name = batch
            .iter()
            .map(|(n, _)| n.as_str())
            .collect::<Vec<_>>()
            .join(", ");
        let jobs: Vec<DeviceJob> = batch.into_iter().map(|(_, j)| j).collect();
        let job = move |rig: &mut Rig| -> Done {
            // Each job has the controller watchdog's whole timeout: it is fed as the job starts.
            let _ = rig.light.status();
            let dones: Vec<Done> = jobs.into_iter().map(|j| j(rig)).collect();
            // ... and as it ends, so that the gap is one job's length at most, not two.
            let _ = rig.light.status();
            Box::new(move |app: &mut App| {
                for d in dones {
                    d(app);
                }
            })
        };
        if let Err(job) = self.rig.lend(&name, job) {
            // No worker thread to be had: the job runs here rather than not at all.
            tracing::warn!("device job `{name}` runs on the UI thread");
            let done = match self.rig.home_mut() {
                Some(rig) => job(rig),
                None => return,
            };
            done(self);
        }
    }

    /// Runs a finished job's continuation.
    fn fold_job(&mut self, result: JobResult<Done>) {
        match result {
            Ok(done) => done(self),
            Err(panic) => self.state.error(format!(
                "a device job failed: {panic} (the devices are back)"
            )),
        }
        self.sync_from_store();
    }

    /// Folds in a finished job, starts the next and replays the keys that waited. Never blocks.
    pub(super) fn poll_jobs(&mut self) {
        if let Some(r) = self.rig.poll() {
            self.fold_job(r);
        }
        self.start_jobs();
        self.replay_keys();
    }

    /// Waits until no device job is out or queued and no key waits (for headless callers and
    /// tests: the console itself never waits).
    pub fn settle(&mut self) {
        loop {
            if let Some(r) = self.rig.wait() {
                self.fold_job(r);
            }
            self.start_jobs();
            self.replay_keys();
            if self.rig.busy().is_none() && self.jobs.is_empty() && self.keys.is_empty() {
                return;
            }
        }
    }

    /// The devices, once every job and key before has run (blocks; for headless callers and
    /// tests).
    pub fn rig(&mut self) -> &mut Rig {
        self.settle();
        self.home()
    }

    /// The devices, waiting for the job out (its continuation runs) but not replaying keys:
    /// what code that runs for a key uses.
    pub(super) fn home(&mut self) -> &mut Rig {
        while self.rig.busy().is_some() {
            if let Some(r) = self.rig.wait() {
                self.fold_job(r);
            }
        }
        self.rig
            .home_mut()
            .expect("the devices are home once no job is out")
    }

    /// Runs the waiting keys while the devices are home.
    pub(super) fn replay_keys(&mut self) {
        debug_assert!(self.keys.len() <= KEY_QUEUE);
        while self.rig.busy().is_none() {
            let Some(k) = self.keys.pop_front() else {
                break;
            };
            self.key_now(k);
        }
    }

    /// A light controller call as a device job, then the levels and status read back; the
    /// outcome shown with what the controller reports.
    pub(super) fn light_job(
        &mut self,
        what: String,
        call: impl FnOnce(&mut super::super::devices::Light) -> Result<(), LightError> + Send + 'static,
    ) {
        let name = what.clone();
        self.device(
            &name,
            Box::new(move |rig: &mut Rig| -> Done {
                let result = call(&mut rig.light);
                // The tracked controller publishes both replies to the store.
                let get = rig.light.get().err();
                let status = rig.light.status().err();
                Box::new(move |app: &mut App| {
                    let read = get.or(status).map(|e| e.to_string());
                    app.light_done(result, read, &what)
                })
            }),
        );
    }
}
