//! The session log: every safety event (arm, disarm, deadman, holds, limit hits, faults) and
//! every console note (task, policy, representation, backend), one JSON object per line, in
//! `<dir>/session-<unix time>.jsonl`. Written on its own thread `srt-session-log`, which
//! also keeps the recent events for the GUI; the control loop only ever `try_send`s to it.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use serde::Serialize;
use srt_core::safety::SafetyEvent;
use srt_core::time::{Clock, Timestamp};
use thiserror::Error;

use crate::bus::lock;

/// Events kept for the GUI.
const RECENT: usize = 5000;

/// The log could not be opened.
#[derive(Debug, Error)]
#[error("cannot write the session log in {dir}: {source}")]
pub struct LogError {
    dir: PathBuf,
    source: std::io::Error,
}

/// A note from the console (not the gate).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Note {
    /// When, on the control clock.
    pub at: Timestamp,
    /// What happened.
    pub text: String,
}

/// The recent history, for the GUI.
#[derive(Debug, Default)]
pub struct Recent {
    /// Safety events, oldest first.
    pub events: VecDeque<SafetyEvent>,
    /// Console notes, oldest first.
    pub notes: VecDeque<Note>,
    /// Lines that could not be written (the disk failed); the GUI shows it.
    pub write_error: Option<String>,
}

/// The log's handles.
pub struct SessionLog {
    events: SyncSender<SafetyEvent>,
    notes: SyncSender<Note>,
    recent: Arc<Mutex<Recent>>,
    path: Option<PathBuf>,
    clock: Arc<dyn Clock>,
    thread: Option<JoinHandle<()>>,
}

#[derive(Serialize)]
#[serde(untagged)]
enum Line<'a> {
    Event(&'a SafetyEvent),
    Note { at: Timestamp, note: &'a str },
}

impl SessionLog {
    /// Opens `<dir>/session-<unix time>.jsonl` (creating `dir`), or keeps events in memory
    /// only when `dir` is `None`.
    pub fn start(dir: Option<&Path>, clock: Arc<dyn Clock>) -> Result<SessionLog, LogError> {
        let (file, path) = match dir {
            Some(dir) => {
                let err = |source| LogError {
                    dir: dir.to_path_buf(),
                    source,
                };
                std::fs::create_dir_all(dir).map_err(err)?;
                let unix_s = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_secs());
                let mut path = dir.join(format!("session-{unix_s}.jsonl"));
                let mut n = 1;
                while path.exists() {
                    path = dir.join(format!("session-{unix_s}-{n}.jsonl"));
                    n += 1;
                }
                let file = File::create(&path).map_err(err)?;
                (Some(BufWriter::new(file)), Some(path))
            }
            None => (None, None),
        };
        let (events, event_rx) = mpsc::sync_channel(4096);
        let (notes, note_rx) = mpsc::sync_channel(1024);
        let recent = Arc::new(Mutex::new(Recent::default()));
        let thread_recent = Arc::clone(&recent);
        let thread = std::thread::Builder::new()
            .name("srt-session-log".to_owned())
            .spawn(move || write_loop(file, &event_rx, &note_rx, &thread_recent))
            .map_err(|source| LogError {
                dir: dir.map(Path::to_path_buf).unwrap_or_default(),
                source,
            })?;
        Ok(SessionLog {
            events,
            notes,
            recent,
            path,
            clock,
            thread: Some(thread),
        })
    }

    /// Where the control loop sends its events.
    pub fn event_sender(&self) -> SyncSender<SafetyEvent> {
        self.events.clone()
    }

    /// Logs a console note now (dropped if the log is far behind).
    pub fn note(&self, text: impl Into<String>) {
        let _ = self.notes.try_send(Note {
            at: self.clock.now(),
            text: text.into(),
        });
    }

    /// A sender for notes from other threads.
    pub fn note_sender(&self) -> SyncSender<Note> {
        self.notes.clone()
    }

    /// The file being written.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// The recent history.
    pub fn recent(&self) -> Arc<Mutex<Recent>> {
        Arc::clone(&self.recent)
    }

    /// Flushes and closes the file (waits for the writer to drain).
    pub fn close(&mut self) {
        // Dropping our senders ends the writer once the other senders are gone too; replace
        // ours with dead ones so the thread sees the disconnect.
        let (dead_events, _) = mpsc::sync_channel(1);
        let (dead_notes, _) = mpsc::sync_channel(1);
        self.events = dead_events;
        self.notes = dead_notes;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for SessionLog {
    fn drop(&mut self) {
        // Do not wait here on senders held elsewhere; the writer flushes every line.
        self.thread.take();
    }
}

fn write_loop(
    mut file: Option<BufWriter<File>>,
    events: &Receiver<SafetyEvent>,
    notes: &Receiver<Note>,
    recent: &Mutex<Recent>,
) {
    let mut write = |line: &Line<'_>, recent: &Mutex<Recent>| {
        let Some(f) = file.as_mut() else { return };
        let result = serde_json::to_writer(&mut *f, line)
            .map_err(std::io::Error::from)
            .and_then(|()| f.write_all(b"\n"))
            .and_then(|()| f.flush());
        if let Err(e) = result {
            lock(recent).write_error = Some(e.to_string());
        }
    };
    let mut events_open = true;
    let mut notes_open = true;
    while events_open || notes_open {
        // Polled, never parked on: the control thread's try_send then never takes a lock.
        match crate::bus::poll_recv(events, Duration::from_millis(20)) {
            Ok(event) => {
                write(&Line::Event(&event), recent);
                let mut r = lock(recent);
                if r.events.len() >= RECENT {
                    r.events.pop_front();
                }
                r.events.push_back(event);
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => events_open = false,
        }
        loop {
            match notes.try_recv() {
                Ok(note) => {
                    write(
                        &Line::Note {
                            at: note.at,
                            note: &note.text,
                        },
                        recent,
                    );
                    let mut r = lock(recent);
                    if r.notes.len() >= RECENT {
                        r.notes.pop_front();
                    }
                    r.notes.push_back(note);
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    notes_open = false;
                    break;
                }
            }
        }
        if !events_open && notes_open {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}
