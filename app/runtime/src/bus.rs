//! How the console's threads talk: latest-value slots (a newer value replaces an unread
//! older one, so a slow reader never backs a writer up) and the per-camera frame times the
//! control loop checks. Every lock here is held only to move or clone a value.
//!
//! The control loop runs on a real-time thread, so the hand-offs it takes part in are built
//! so that it never waits for a normal-priority thread and allocates nothing in steady state:
//! [`AnchorHistory`] (a seqlock ring of measured poses, atomics only), [`SnapshotSlot`] (a
//! pool of snapshots swapped in with `try_lock`), [`FailureQueue`] (policy failures nothing
//! overwrites), the `try_` variants of [`Latest`] and [`CameraTimes::fill`].

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering, fence};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, TryLockError};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use srt_core::backend::{ArmState, RobotState};
use srt_core::camera::{CameraId, PerCamera};
use srt_core::frames::{ArmId, Bimanual, Pose, pose_from_parts};
use srt_core::time::Timestamp;

/// How often [`poll_recv`] looks, milliseconds.
const POLL_MS: u64 = 2;

/// Waits up to `timeout` for a value from `rx` by looking every 2 ms, never parking on the
/// channel. Why: a receiver parked in `recv`/`recv_timeout` makes every `try_send` to it
/// take the channel's internal lock to wake it, and the control thread, at real-time
/// priority, must never take a lock a normal-priority thread can hold. The consumers of
/// what the control thread sends (the control record, the session log, taps) poll instead.
pub fn poll_recv<T>(
    rx: &std::sync::mpsc::Receiver<T>,
    timeout: std::time::Duration,
) -> Result<T, std::sync::mpsc::RecvTimeoutError> {
    use std::sync::mpsc::{RecvTimeoutError, TryRecvError};
    let started = std::time::Instant::now();
    loop {
        match rx.try_recv() {
            Ok(value) => return Ok(value),
            Err(TryRecvError::Disconnected) => return Err(RecvTimeoutError::Disconnected),
            Err(TryRecvError::Empty) if started.elapsed() >= timeout => {
                return Err(RecvTimeoutError::Timeout);
            }
            Err(TryRecvError::Empty) => {
                std::thread::sleep(std::time::Duration::from_millis(POLL_MS));
            }
        }
    }
}

/// Locks `mutex`, ignoring poisoning: every value behind these locks is replaced whole, so a
/// panic elsewhere cannot leave one half-written.
pub fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Locks `mutex` if no one holds it, without waiting (ignoring poisoning, as [`lock`] does):
/// how the real-time control thread takes a lock a normal-priority thread may hold.
pub fn try_lock<T>(mutex: &Mutex<T>) -> Option<MutexGuard<'_, T>> {
    match mutex.try_lock() {
        Ok(guard) => Some(guard),
        Err(TryLockError::Poisoned(poisoned)) => Some(poisoned.into_inner()),
        Err(TryLockError::WouldBlock) => None,
    }
}

pub use srt_core::thread::StoppableThread;

/// A one-value mailbox: `put` replaces whatever is unread.
#[derive(Debug)]
pub struct Latest<T> {
    slot: Mutex<Option<T>>,
    /// Values ever put; lets a reader see that something new arrived without taking it.
    version: AtomicU64,
    /// Values replaced before anyone read them.
    overwritten: AtomicU64,
}

impl<T> Default for Latest<T> {
    fn default() -> Self {
        Latest {
            slot: Mutex::new(None),
            version: AtomicU64::new(0),
            overwritten: AtomicU64::new(0),
        }
    }
}

impl<T> Latest<T> {
    /// An empty mailbox.
    pub fn new() -> Self {
        Self::default()
    }

    /// Puts `value`, replacing an unread one.
    pub fn put(&self, value: T) {
        // The replaced value is dropped after the lock is released, not under it.
        let replaced = lock(&self.slot).replace(value);
        self.note_put(replaced.is_some());
    }

    /// Puts `value` unless another thread holds the slot right now, in which case `value`
    /// comes back so the caller can try again (the control thread: next tick). Never waits.
    /// A replaced unread value is dropped on the caller's thread, after the lock is released.
    pub fn try_put(&self, value: T) -> Result<(), T> {
        let replaced = match try_lock(&self.slot) {
            Some(mut slot) => slot.replace(value),
            None => return Err(value),
        };
        self.note_put(replaced.is_some());
        Ok(())
    }

    fn note_put(&self, replaced: bool) {
        if replaced {
            self.overwritten.fetch_add(1, Ordering::Relaxed);
        }
        self.version.fetch_add(1, Ordering::Release);
    }

    /// Takes the unread value, if any.
    pub fn take(&self) -> Option<T> {
        lock(&self.slot).take()
    }

    /// Takes the unread value if there is one and no other thread holds the slot right now;
    /// `None` otherwise (a value behind a busy lock stays there for the next try). Never
    /// waits.
    pub fn try_take(&self) -> Option<T> {
        try_lock(&self.slot)?.take()
    }

    /// How many values were ever put.
    pub fn version(&self) -> u64 {
        self.version.load(Ordering::Acquire)
    }

    /// How many values were replaced unread.
    pub fn overwritten(&self) -> u64 {
        self.overwritten.load(Ordering::Relaxed)
    }
}

impl<T: Clone> Latest<T> {
    /// A copy of the unread value, leaving it in place.
    pub fn peek(&self) -> Option<T> {
        lock(&self.slot).clone()
    }
}

/// The newest capture time of each camera, written by the camera thread and read by the
/// control loop every tick without a lock.
#[derive(Debug, Default)]
pub struct CameraTimes {
    /// Nanoseconds on the console clock, plus one (0 means no frame yet).
    nanos_plus_one: PerCamera<AtomicU64>,
}

/// How many cameras there are ([`CameraId::ALL`]): the size of [`CameraTimes::fill`]'s buffer.
pub const CAMERA_COUNT: usize = CameraId::ALL.len();

impl CameraTimes {
    /// Records a frame of `camera` captured at `at`.
    pub fn record(&self, camera: CameraId, at: Timestamp) {
        self.nanos_plus_one[camera].store(at.as_nanos() + 1, Ordering::Release);
    }

    /// The newest capture time of `camera`.
    pub fn get(&self, camera: CameraId) -> Option<Timestamp> {
        match self.nanos_plus_one[camera].load(Ordering::Acquire) {
            0 => None,
            n => Some(Timestamp::from_nanos(n - 1)),
        }
    }

    /// Every camera that has delivered, with its newest capture time.
    pub fn all(&self) -> Vec<(CameraId, Timestamp)> {
        CameraId::ALL
            .into_iter()
            .filter_map(|c| self.get(c).map(|t| (c, t)))
            .collect()
    }

    /// Writes every camera that has delivered, with its newest capture time, to the front of
    /// `out` in [`CameraId::ALL`] order and returns how many (`n`): `&out[..n]` is what
    /// [`all`] returns, without allocating (for the control loop's every tick). The rest of
    /// `out` is left as it was.
    ///
    /// [`all`]: CameraTimes::all
    pub fn fill(&self, out: &mut [(CameraId, Timestamp); CAMERA_COUNT]) -> usize {
        let mut n = 0;
        for camera in CameraId::ALL {
            if let Some(at) = self.get(camera) {
                out[n] = (camera, at);
                n += 1;
            }
        }
        n
    }
}

/// One arm's measurement as [`AnchorHistory`] keeps it: what a chunk is decoded against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnchorSample {
    /// The measured tool pose in the camera frame.
    pub camera_from_tool: Pose,
    /// The measured jaw angle, radians.
    pub jaw_rad: f64,
    /// When the arm was measured, on the console's clock.
    pub measured_at: Timestamp,
}

impl AnchorSample {
    /// The sample of one arm's state.
    pub fn of(arm: &ArmState) -> Self {
        AnchorSample {
            camera_from_tool: arm.measured_camera_from_tool,
            jaw_rad: arm.measured_jaw_rad,
            measured_at: arm.measured_at,
        }
    }

    /// The words a slot stores: translation x y z, quaternion i j k w, jaw (f64 bits), then
    /// the measurement time in nanoseconds. Bits, not values, so a read gives back exactly
    /// what was written.
    fn to_words(self) -> [u64; ANCHOR_WORDS] {
        let t = self.camera_from_tool.translation.vector;
        let q = self.camera_from_tool.rotation.coords;
        [
            t.x.to_bits(),
            t.y.to_bits(),
            t.z.to_bits(),
            q.x.to_bits(),
            q.y.to_bits(),
            q.z.to_bits(),
            q.w.to_bits(),
            self.jaw_rad.to_bits(),
            self.measured_at.as_nanos(),
        ]
    }

    fn from_words(w: [u64; ANCHOR_WORDS]) -> Self {
        let f = |i: usize| f64::from_bits(w[i]);
        // The quaternion was unit when written and its bits come back unchanged, so it needs
        // no renormalising (which could move it by an ulp).
        let rotation = UnitQuaternion::new_unchecked(Quaternion::new(f(6), f(3), f(4), f(5)));
        AnchorSample {
            camera_from_tool: pose_from_parts(Vector3::new(f(0), f(1), f(2)), rotation),
            jaw_rad: f(7),
            measured_at: Timestamp::from_nanos(w[8]),
        }
    }
}

/// 64-bit words per arm in an [`AnchorHistory`] slot (see [`AnchorSample::to_words`]).
const ANCHOR_WORDS: usize = 9;

/// How often a reader retries a slot the writer is rewriting before it skips it. A write is
/// a few dozen stores, so one retry nearly always suffices; the bound keeps a reader from
/// spinning if it is preempted for longer than a whole lap of the ring.
const ANCHOR_READ_ATTEMPTS: usize = 16;

/// One robot state in the ring, guarded by its own sequence number (a seqlock).
#[derive(Debug, Default)]
struct AnchorSlot {
    /// 0: never written; odd: being written; even: stable. Bumped twice by every write.
    sequence: AtomicU64,
    /// Each arm's words, in [`ArmId::index`] order.
    arms: [[AtomicU64; ANCHOR_WORDS]; 2],
}

impl AnchorSlot {
    /// A consistent copy of both arms' words: `None` if the slot was never written or kept
    /// changing under the reader.
    fn read(&self) -> Option<[[u64; ANCHOR_WORDS]; 2]> {
        for _ in 0..ANCHOR_READ_ATTEMPTS {
            // Acquire: if this sees a finished write, the reads below see its words (or later).
            let before = self.sequence.load(Ordering::Acquire);
            if before == 0 {
                return None;
            }
            if before.is_multiple_of(2) {
                let mut words = [[0; ANCHOR_WORDS]; 2];
                for (out, cells) in words.iter_mut().zip(&self.arms) {
                    for (word, cell) in out.iter_mut().zip(cells) {
                        *word = cell.load(Ordering::Relaxed);
                    }
                }
                // If any word above came from a write that began after `before`, this fence
                // pairs with that write's release fence, so the load below sees its odd mark.
                fence(Ordering::Acquire);
                if self.sequence.load(Ordering::Relaxed) == before {
                    return Some(words);
                }
            }
            std::hint::spin_loop();
        }
        None
    }
}

/// Recent measured poses of both arms, so inference can decode a chunk against the pose
/// measured when its frames were captured. Replaces a locked queue of whole robot states: the
/// control thread writes ([`AnchorWriter::push`]) with atomic stores only, so it never waits
/// for, nor allocates for, a reader; readers ([`AnchorHistory::nearest`]) copy slots out
/// under per-slot sequence numbers and never see a half-written sample.
///
/// Made with [`AnchorWriter::new`]; share it as `Arc<AnchorHistory>`.
#[derive(Debug)]
pub struct AnchorHistory {
    slots: Box<[AnchorSlot]>,
    /// States ever pushed; the newest is in slot `(pushed - 1) % capacity`.
    pushed: AtomicU64,
}

impl AnchorHistory {
    /// How many states it keeps.
    pub fn capacity(&self) -> usize {
        self.slots.len()
    }

    /// How many states were ever pushed.
    pub fn pushed(&self) -> u64 {
        self.pushed.load(Ordering::Acquire)
    }

    /// How many states it holds now (at most [`capacity`](AnchorHistory::capacity)).
    pub fn len(&self) -> usize {
        usize::try_from(self.pushed()).map_or(self.capacity(), |n| n.min(self.capacity()))
    }

    /// Whether nothing was pushed yet.
    pub fn is_empty(&self) -> bool {
        self.pushed() == 0
    }

    /// `arm`'s sample whose own measurement time is nearest `at` (on a tie, the newer one).
    /// `None` before the first push. Each arm is measured on its own on the real robot, so
    /// the two arms' nearest samples may come from different states.
    pub fn nearest(&self, arm: ArmId, at: Timestamp) -> Option<AnchorSample> {
        let mut best: Option<(u64, [u64; ANCHOR_WORDS])> = None;
        self.scan(|words| consider(&mut best, words[arm.index()], at));
        best.map(|(_, w)| AnchorSample::from_words(w))
    }

    /// Each arm's sample nearest `at`, chosen independently as [`nearest`] does.
    ///
    /// [`nearest`]: AnchorHistory::nearest
    pub fn nearest_both(&self, at: Timestamp) -> Option<Bimanual<AnchorSample>> {
        let mut psm1 = None;
        let mut psm2 = None;
        self.scan(|words| {
            consider(&mut psm1, words[ArmId::Psm1.index()], at);
            consider(&mut psm2, words[ArmId::Psm2.index()], at);
        });
        Some(Bimanual::new(
            AnchorSample::from_words(psm1?.1),
            AnchorSample::from_words(psm2?.1),
        ))
    }

    /// Both arms' samples of the newest state that could be read.
    pub fn newest_both(&self) -> Option<Bimanual<AnchorSample>> {
        let mut newest = None;
        self.scan(|words| {
            if newest.is_none() {
                newest = Some(words);
            }
        });
        newest.map(|w| {
            Bimanual::new(
                AnchorSample::from_words(w[ArmId::Psm1.index()]),
                AnchorSample::from_words(w[ArmId::Psm2.index()]),
            )
        })
    }

    /// Calls `visit` with every readable slot's words, newest first (as of the start of the
    /// scan: slots rewritten during it give their newer state). Allocates nothing.
    fn scan(&self, mut visit: impl FnMut([[u64; ANCHOR_WORDS]; 2])) {
        let pushed = self.pushed();
        let capacity = self.slots.len() as u64;
        for age in 0..pushed.min(capacity) {
            let index = (pushed - 1 - age) % capacity;
            let words = usize::try_from(index)
                .ok()
                .and_then(|i| self.slots.get(i))
                .and_then(AnchorSlot::read);
            if let Some(words) = words {
                visit(words);
            }
        }
    }
}

/// Keeps `words` in `best` if its time is strictly nearer `at` (so with a newest-first scan,
/// ties go to the newer sample).
fn consider(
    best: &mut Option<(u64, [u64; ANCHOR_WORDS])>,
    words: [u64; ANCHOR_WORDS],
    at: Timestamp,
) {
    let distance = words[ANCHOR_WORDS - 1].abs_diff(at.as_nanos());
    if best.is_none_or(|(d, _)| distance < d) {
        *best = Some((distance, words));
    }
}

/// The one writer of an [`AnchorHistory`], owned by the control thread. It is not `Clone` and
/// [`push`](AnchorWriter::push) takes `&mut self`: the seqlock is only sound with a single
/// writer, and the type makes a second one impossible.
#[derive(Debug)]
pub struct AnchorWriter {
    history: Arc<AnchorHistory>,
    /// Mirrors `history.pushed`, which only this writer changes.
    pushed: u64,
}

impl AnchorWriter {
    /// A history keeping the newest `capacity` states (at least one), and its writer.
    pub fn new(capacity: usize) -> Self {
        let slots = (0..capacity.max(1))
            .map(|_| AnchorSlot::default())
            .collect();
        AnchorWriter {
            history: Arc::new(AnchorHistory {
                slots,
                pushed: AtomicU64::new(0),
            }),
            pushed: 0,
        }
    }

    /// The history, for readers.
    pub fn history(&self) -> Arc<AnchorHistory> {
        Arc::clone(&self.history)
    }

    /// Records both arms' measurements in `state`, over the oldest when full. Wait-free:
    /// a fixed number of atomic stores, no lock, no allocation.
    pub fn push(&mut self, state: &RobotState) {
        let history = &*self.history;
        let capacity = history.slots.len() as u64;
        let Some(slot) = usize::try_from(self.pushed % capacity)
            .ok()
            .and_then(|i| history.slots.get(i))
        else {
            return;
        };
        let sequence = slot.sequence.load(Ordering::Relaxed);
        // Odd: readers now reject what they copy from this slot.
        slot.sequence.store(sequence + 1, Ordering::Relaxed);
        // Keeps the odd mark ahead of the words for any reader that sees one of them.
        fence(Ordering::Release);
        for arm in ArmId::ALL {
            let words = AnchorSample::of(state.arms.get(arm)).to_words();
            for (cell, word) in slot.arms[arm.index()].iter().zip(words) {
                cell.store(word, Ordering::Relaxed);
            }
        }
        // Release: a reader that sees this even mark sees every word above.
        slot.sequence.store(sequence + 2, Ordering::Release);
        self.pushed += 1;
        history.pushed.store(self.pushed, Ordering::Release);
    }
}

/// How many spare snapshots a [`SnapshotSlot`] keeps besides the published one: enough for a
/// few readers each holding an older one at once.
pub const SNAPSHOT_SPARES: usize = 4;

/// What a [`SnapshotSlot`] and its readers share.
#[derive(Debug)]
struct SnapshotShared<T> {
    /// The newest published value. Readers lock it only to clone the `Arc` (one atomic
    /// increment); the writer only ever `try_lock`s it.
    current: Mutex<Arc<T>>,
    /// Values published (swapped in).
    version: AtomicU64,
    /// Publishes that had to copy a value because every spare was still held by a reader.
    fallback_allocations: AtomicU64,
    /// Publishes whose swap was put off to the next publish because a reader held the lock.
    deferred: AtomicU64,
}

/// Publishes a value (the GUI's snapshot) from the real-time control thread to any number of
/// readers ([`SnapshotReader`]), without allocating in steady state and without ever waiting
/// on a lock a reader holds.
///
/// The writer owns a small pool of `Arc<T>`. [`publish`](SnapshotSlot::publish) takes a
/// spare no reader holds, updates it in place and swaps it in with `try_lock`; the value
/// swapped out becomes a spare. If a reader holds the lock at that instant, the new value
/// stays pending and the next publish (or [`flush`](SnapshotSlot::flush)) updates it again
/// and retries, so readers may see the previous value for one more period. If every spare is
/// still held by a reader, one is copied into a new allocation (counted in
/// [`fallback_allocations`](SnapshotSlot::fallback_allocations)) and the held one is left to
/// its reader; the pool never grows.
#[derive(Debug)]
pub struct SnapshotSlot<T> {
    shared: Arc<SnapshotShared<T>>,
    /// Values not published now; a spare with no other `Arc` is free to update. Together with
    /// `pending` they are always the pool's size (at least 1).
    spares: Vec<Arc<T>>,
    /// An updated value not swapped in yet; no reader can hold it.
    pending: Option<Arc<T>>,
}

impl<T: Clone> SnapshotSlot<T> {
    /// A slot publishing `initial`, with [`SNAPSHOT_SPARES`] spares.
    pub fn new(initial: T) -> Self {
        Self::with_spares(initial, SNAPSHOT_SPARES)
    }

    /// A slot publishing `initial`, with `spares` spares (at least 1), made now by cloning
    /// `initial` so that publishing need not allocate.
    pub fn with_spares(initial: T, spares: usize) -> Self {
        let spares = (0..spares.max(1))
            .map(|_| Arc::new(initial.clone()))
            .collect();
        SnapshotSlot {
            shared: Arc::new(SnapshotShared {
                current: Mutex::new(Arc::new(initial)),
                version: AtomicU64::new(0),
                fallback_allocations: AtomicU64::new(0),
                deferred: AtomicU64::new(0),
            }),
            spares,
            pending: None,
        }
    }

    /// Publishes a new value: `update` is given a spare value to overwrite in place. It holds
    /// an older value (some earlier publish, or `initial`), not the current one, so `update`
    /// must set every field (`clone_from`, `clear` + `extend` reuse a field's allocation).
    /// Returns whether readers see it now (`false`: a reader held the lock, and it goes out
    /// with the next publish or [`flush`](SnapshotSlot::flush)). Never waits.
    pub fn publish(&mut self, update: impl FnOnce(&mut T)) -> bool {
        let Some(mut next) = self.pending.take().or_else(|| self.take_spare()) else {
            // Cannot happen: spares plus pending always number at least one.
            return false;
        };
        if Arc::get_mut(&mut next).is_none() {
            // Every spare is held by a reader: `make_mut` copies this one and leaves the
            // original to its reader.
            self.shared
                .fallback_allocations
                .fetch_add(1, Ordering::Relaxed);
        }
        update(Arc::make_mut(&mut next));
        self.offer(next)
    }

    /// Applies `prepare` to every buffer no reader holds (the spares, a pending value, and
    /// the current one if unshared): called before publishing starts, it gives each buffer
    /// the capacity it will need, so that no later publish grows one. Never waits.
    pub fn prepare_all(&mut self, mut prepare: impl FnMut(&mut T)) {
        for spare in &mut self.spares {
            if let Some(t) = Arc::get_mut(spare) {
                prepare(t);
            }
        }
        if let Some(t) = self.pending.as_mut().and_then(Arc::get_mut) {
            prepare(t);
        }
        if let Some(mut current) = try_lock(&self.shared.current)
            && let Some(t) = Arc::get_mut(&mut current)
        {
            prepare(t);
        }
    }

    /// Retries swapping in a pending value, if there is one; whether nothing is pending now.
    /// Never waits.
    pub fn flush(&mut self) -> bool {
        match self.pending.take() {
            Some(next) => self.offer(next),
            None => true,
        }
    }

    /// A spare no reader holds, else any spare (which `publish` then copies).
    fn take_spare(&mut self) -> Option<Arc<T>> {
        // No `Weak` is ever made, so a strong count of 1 means only this writer holds it, and
        // since readers only clone the published `Arc`, a spare's count never rises again.
        let free = self.spares.iter().position(|s| Arc::strong_count(s) == 1);
        let index = free.unwrap_or(0);
        (index < self.spares.len()).then(|| self.spares.swap_remove(index))
    }

    fn offer(&mut self, mut next: Arc<T>) -> bool {
        let Some(mut current) = try_lock(&self.shared.current) else {
            self.shared.deferred.fetch_add(1, Ordering::Relaxed);
            self.pending = Some(next);
            return false;
        };
        std::mem::swap(&mut *current, &mut next);
        drop(current);
        self.shared.version.fetch_add(1, Ordering::Release);
        // Within the capacity the pool was made with: no allocation.
        self.spares.push(next);
        true
    }
}

impl<T> SnapshotSlot<T> {
    /// A reader handle.
    pub fn reader(&self) -> SnapshotReader<T> {
        SnapshotReader {
            shared: Arc::clone(&self.shared),
        }
    }

    /// Whether an updated value is waiting to be swapped in.
    pub fn is_pending(&self) -> bool {
        self.pending.is_some()
    }

    /// Publishes that had to allocate because every spare was held by a reader.
    pub fn fallback_allocations(&self) -> u64 {
        self.shared.fallback_allocations.load(Ordering::Relaxed)
    }

    /// Publishes whose swap was put off because a reader held the lock.
    pub fn deferred(&self) -> u64 {
        self.shared.deferred.load(Ordering::Relaxed)
    }
}

/// A reader of a [`SnapshotSlot`]: cheap to clone, one per thread or widget as convenient.
#[derive(Debug)]
pub struct SnapshotReader<T> {
    shared: Arc<SnapshotShared<T>>,
}

impl<T> Clone for SnapshotReader<T> {
    fn clone(&self) -> Self {
        SnapshotReader {
            shared: Arc::clone(&self.shared),
        }
    }
}

impl<T> SnapshotReader<T> {
    /// The newest published value. Holding it as long as you like never blocks the writer
    /// (it only keeps that value out of the writer's pool).
    pub fn latest(&self) -> Arc<T> {
        Arc::clone(&lock(&self.shared.current))
    }

    /// How many values were published (swapped in) so far.
    pub fn version(&self) -> u64 {
        self.shared.version.load(Ordering::Acquire)
    }

    /// Publishes that had to allocate because every spare was held by a reader.
    pub fn fallback_allocations(&self) -> u64 {
        self.shared.fallback_allocations.load(Ordering::Relaxed)
    }

    /// Publishes whose swap was put off because a reader held the lock.
    pub fn deferred(&self) -> u64 {
        self.shared.deferred.load(Ordering::Relaxed)
    }
}

/// Policy failures (NaN output, decode error) on their way from inference to the control
/// loop. Unlike a [`Latest`] slot nothing overwrites them: a good chunk arriving after a
/// failure cannot hide it. Bounded; when full, a new failure is dropped and counted (the
/// unread ones stay, and the gate faults on the first anyway).
#[derive(Debug)]
pub struct FailureQueue {
    queue: Mutex<VecDeque<String>>,
    capacity: usize,
    /// The queue's length, updated under the lock: lets the consumer see it is empty (every
    /// tick, nearly always) without touching the lock.
    queued: AtomicUsize,
    dropped: AtomicU64,
}

impl FailureQueue {
    /// A queue holding up to `capacity` unread failures (at least one), allocated now.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        FailureQueue {
            queue: Mutex::new(VecDeque::with_capacity(capacity)),
            capacity,
            queued: AtomicUsize::new(0),
            dropped: AtomicU64::new(0),
        }
    }

    /// Queues `failure` (any thread); `false` if the queue was full and it was dropped.
    pub fn push(&self, failure: String) -> bool {
        let mut queue = lock(&self.queue);
        if queue.len() >= self.capacity {
            drop(queue);
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        queue.push_back(failure);
        self.queued.store(queue.len(), Ordering::Release);
        true
    }

    /// The oldest unread failure, for the control thread. Never waits: `None` when the queue
    /// is empty or a producer holds it right now (its failures are there next time).
    pub fn try_pop(&self) -> Option<String> {
        if self.queued.load(Ordering::Acquire) == 0 {
            return None;
        }
        let mut queue = try_lock(&self.queue)?;
        let failure = queue.pop_front();
        self.queued.store(queue.len(), Ordering::Release);
        failure
    }

    /// How many unread failures there are.
    pub fn len(&self) -> usize {
        self.queued.load(Ordering::Acquire)
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Failures dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// The `q` quantile (0 to 1, nearest rank) of `values`; 0 when there are none.
pub fn quantile(values: impl IntoIterator<Item = f64>, q: f64) -> f64 {
    let mut sorted: Vec<f64> = values.into_iter().collect();
    if sorted.is_empty() {
        return 0.0;
    }
    sorted.sort_by(f64::total_cmp);
    let i = ((sorted.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;

    #[test]
    fn latest_keeps_only_the_newest_and_counts_what_it_dropped() {
        let slot = Latest::new();
        slot.put(1);
        slot.put(2);
        assert_eq!(slot.peek(), Some(2));
        assert_eq!(slot.take(), Some(2));
        assert_eq!(slot.take(), None);
        assert_eq!(slot.version(), 2);
        assert_eq!(slot.overwritten(), 1);
    }

    #[test]
    #[allow(clippy::float_cmp)] // exact picks from the input
    fn quantiles_take_the_nearest_rank() {
        assert_eq!(quantile([], 0.5), 0.0);
        assert_eq!(quantile([3.0, 1.0, 2.0], 0.5), 2.0);
        assert_eq!(quantile((1..=100).map(f64::from), 0.99), 99.0);
        assert_eq!(quantile([5.0, 1.0], 1.0), 5.0);
    }

    #[test]
    fn camera_times_distinguish_none_from_time_zero() {
        let times = CameraTimes::default();
        assert_eq!(times.get(CameraId::WristPsm1), None);
        times.record(CameraId::WristPsm1, Timestamp::ZERO);
        assert_eq!(times.get(CameraId::WristPsm1), Some(Timestamp::ZERO));
        assert_eq!(times.all(), vec![(CameraId::WristPsm1, Timestamp::ZERO)]);
    }

    #[test]
    fn latest_try_variants_never_wait_on_a_held_slot() {
        let slot = Latest::new();
        assert_eq!(slot.try_put(1), Ok(()));
        {
            let _held = lock(&slot.slot);
            assert_eq!(slot.try_take(), None, "a held slot reads as nothing yet");
            assert_eq!(slot.try_put(2), Err(2), "a held slot hands the value back");
        }
        assert_eq!(slot.version(), 1);
        assert_eq!(slot.try_put(3), Ok(()));
        assert_eq!(slot.overwritten(), 1);
        assert_eq!(slot.try_take(), Some(3));
        assert_eq!(slot.try_take(), None);
        assert_eq!(slot.version(), 2);
    }

    #[test]
    fn camera_times_fill_a_buffer_as_all_lists_them() {
        let times = CameraTimes::default();
        let mut buffer = [(CameraId::EndoscopeLeft, Timestamp::ZERO); CAMERA_COUNT];
        assert_eq!(times.fill(&mut buffer), 0);
        times.record(CameraId::WristPsm1, Timestamp::from_nanos(7));
        times.record(CameraId::EndoscopeLeft, Timestamp::from_nanos(9));
        let n = times.fill(&mut buffer);
        assert_eq!(n, 2);
        assert_eq!(buffer[..n], times.all()[..]);
        assert_eq!(
            buffer[..n],
            [
                (CameraId::EndoscopeLeft, Timestamp::from_nanos(9)),
                (CameraId::WristPsm1, Timestamp::from_nanos(7)),
            ]
        );
    }

    fn robot(psm1: ArmState, psm2: ArmState) -> RobotState {
        RobotState {
            received_at: psm1.measured_at.max(psm2.measured_at),
            arms: Bimanual::new(psm1, psm2),
            operator_present: None,
        }
    }

    /// An arm measured at `ms` milliseconds, its pose and jaw telling the sample apart.
    fn arm_at_ms(ms: u64) -> ArmState {
        let f = ms as f64;
        let rotation = UnitQuaternion::from_euler_angles(0.01 * f, -0.02 * f, 0.03 * f);
        let pose = pose_from_parts(Vector3::new(f, -f, 0.5 * f), rotation);
        ArmState::ready(pose, 0.001 * f, Timestamp::from_nanos(ms * 1_000_000))
    }

    fn ms(at: u64) -> Timestamp {
        Timestamp::from_nanos(at * 1_000_000)
    }

    #[test]
    fn anchor_history_picks_each_arms_own_nearest_measurement() {
        let mut writer = AnchorWriter::new(10);
        let history = writer.history();
        assert!(history.is_empty());
        assert_eq!(history.nearest(ArmId::Psm1, ms(5)), None);
        assert_eq!(history.nearest_both(ms(5)), None);
        assert_eq!(history.newest_both(), None);
        // The arms are measured at different times, as on the real robot.
        for (psm1, psm2) in [(10, 14), (20, 24), (30, 34)] {
            writer.push(&robot(arm_at_ms(psm1), arm_at_ms(psm2)));
        }
        assert_eq!(history.len(), 3);
        let nearest = |arm, at| history.nearest(arm, ms(at)).map(|s| s.measured_at);
        assert_eq!(nearest(ArmId::Psm1, 23), Some(ms(20)));
        assert_eq!(nearest(ArmId::Psm2, 23), Some(ms(24)));
        assert_eq!(nearest(ArmId::Psm1, 0), Some(ms(10)));
        assert_eq!(nearest(ArmId::Psm2, 1000), Some(ms(34)));
        assert_eq!(
            nearest(ArmId::Psm1, 25),
            Some(ms(30)),
            "a tie goes to the newer"
        );

        let both = history.nearest_both(ms(23));
        assert_eq!(
            both,
            Some(Bimanual::new(
                AnchorSample::of(&arm_at_ms(20)),
                AnchorSample::of(&arm_at_ms(24))
            )),
            "each arm on its own, pose and jaw exactly as pushed"
        );
        assert_eq!(
            history.newest_both(),
            Some(Bimanual::new(
                AnchorSample::of(&arm_at_ms(30)),
                AnchorSample::of(&arm_at_ms(34))
            ))
        );
    }

    #[test]
    fn anchor_history_keeps_the_newest_capacity_states() {
        let mut writer = AnchorWriter::new(3);
        let history = writer.history();
        for at in 1..=5 {
            writer.push(&robot(arm_at_ms(at), arm_at_ms(at)));
        }
        assert_eq!(
            (history.len(), history.capacity(), history.pushed()),
            (3, 3, 5)
        );
        let nearest = |at| history.nearest(ArmId::Psm1, ms(at)).map(|s| s.measured_at);
        assert_eq!(nearest(0), Some(ms(3)), "1 and 2 were overwritten");
        assert_eq!(nearest(4), Some(ms(4)));
        assert_eq!(nearest(99), Some(ms(5)));
        assert_eq!(
            history.newest_both().map(|b| b.psm2.measured_at),
            Some(ms(5))
        );
        // A capacity of 0 still keeps the newest state.
        let mut one = AnchorWriter::new(0);
        one.push(&robot(arm_at_ms(1), arm_at_ms(1)));
        one.push(&robot(arm_at_ms(2), arm_at_ms(2)));
        assert_eq!(one.history().capacity(), 1);
        assert_eq!(
            one.history()
                .nearest(ArmId::Psm2, ms(1))
                .map(|s| s.measured_at),
            Some(ms(2))
        );
    }

    /// An arm state whose every field follows from `n` (`sign` tells the arms apart), so a
    /// sample mixing two writes is caught.
    fn counted_arm(n: u64, sign: f64) -> ArmState {
        let f = n as f64;
        let rotation = UnitQuaternion::from_euler_angles(sign * f * 1e-3, f * 2e-3, f * 3e-3);
        let pose = pose_from_parts(Vector3::new(sign * f, 2.0 * f, 3.0 * f), rotation);
        ArmState::ready(pose, sign * f, Timestamp::from_nanos(n))
    }

    fn assert_counted(sample: &AnchorSample, sign: f64) {
        let n = sample.measured_at.as_nanos();
        assert_eq!(
            sample.to_words(),
            AnchorSample::of(&counted_arm(n, sign)).to_words(),
            "the sample measured at {n} ns mixes writes"
        );
    }

    #[test]
    fn anchor_history_readers_never_see_a_torn_sample() {
        const MIN_STATES: u64 = 200_000;
        const MIN_READS: u64 = 20_000;
        // A small ring, so the writer laps it constantly under the reader's feet.
        let mut writer = AnchorWriter::new(4);
        let history = writer.history();
        let done = AtomicBool::new(false);
        let reads = AtomicU64::new(0);
        let started = std::time::Instant::now();
        std::thread::scope(|s| {
            s.spawn(|| {
                let mut at = 0_u64;
                while !done.load(Ordering::Acquire) {
                    at = (at + 7919) % MIN_STATES;
                    let both = history.nearest_both(Timestamp::from_nanos(at));
                    if let Some(both) = both {
                        assert_counted(&both.psm1, 1.0);
                        assert_counted(&both.psm2, -1.0);
                        reads.fetch_add(1, Ordering::Relaxed);
                    }
                    if let Some(one) = history.nearest(ArmId::Psm2, Timestamp::from_nanos(at)) {
                        assert_counted(&one, -1.0);
                    }
                }
            });
            let mut n = 0;
            // Both bounds, so the two threads overlap even when the machine is busy, and a
            // time cap so the test stays short.
            while (n < MIN_STATES || reads.load(Ordering::Relaxed) < MIN_READS)
                && started.elapsed().as_secs_f64() < 1.5
            {
                n += 1;
                writer.push(&robot(counted_arm(n, 1.0), counted_arm(n, -1.0)));
            }
            done.store(true, Ordering::Release);
        });
        assert!(reads.load(Ordering::Relaxed) > 0, "the reader never read");
        let newest = history.newest_both();
        assert_eq!(
            newest.map(|b| b.psm1.measured_at.as_nanos()),
            Some(history.pushed())
        );
    }

    /// A snapshot with a heap part, like the control loop's.
    #[derive(Debug, Clone, Default, PartialEq)]
    struct Snap {
        n: u64,
        items: Vec<u64>,
    }

    fn fill_snap(snap: &mut Snap, n: u64) {
        snap.n = n;
        snap.items.clear();
        snap.items.extend(0..n % 8);
    }

    #[test]
    fn snapshot_readers_see_the_newest_value() {
        let mut slot = SnapshotSlot::new(Snap::default());
        let reader = slot.reader();
        let other = reader.clone();
        assert_eq!(*reader.latest(), Snap::default());
        for n in 1..=20 {
            assert!(slot.publish(|s| fill_snap(s, n)));
            assert_eq!(reader.latest().n, n);
            assert_eq!(other.latest().items.len() as u64, n % 8);
        }
        assert_eq!(other.version(), 20);
        assert!(!slot.is_pending());
    }

    #[test]
    fn prepare_all_reaches_every_buffer_of_the_pool() {
        let mut slot = SnapshotSlot::new(Vec::<u64>::new());
        slot.prepare_all(|v| v.reserve(64));
        let reader = slot.reader();
        // Publishing rotates the pool in an order of its own; every buffer it hands out
        // must already have the capacity.
        for i in 0..50 {
            let held = (i % 3 == 0).then(|| reader.latest());
            slot.publish(|v| {
                assert!(v.capacity() >= 64, "publish {i}: capacity {}", v.capacity());
                v.clear();
                v.push(i);
            });
            drop(held);
        }
        assert_eq!(*reader.latest(), vec![49]);
    }

    #[test]
    fn snapshot_publishing_reuses_its_pool_in_steady_state() {
        let mut slot = SnapshotSlot::new(Snap::default());
        let reader = slot.reader();
        let mut buffers = std::collections::HashSet::new();
        for n in 1..=1000 {
            assert!(slot.publish(|s| fill_snap(s, n)));
            // A reader that looks and lets go, as the GUI does each frame.
            let seen = reader.latest();
            assert_eq!(seen.n, n);
            buffers.insert(Arc::as_ptr(&seen) as usize);
        }
        assert_eq!(slot.fallback_allocations(), 0);
        assert_eq!(slot.deferred(), 0);
        assert!(
            buffers.len() <= SNAPSHOT_SPARES + 1,
            "{} distinct buffers",
            buffers.len()
        );
    }

    #[test]
    fn a_reader_holding_a_snapshot_does_not_hold_up_publishing() {
        let mut slot = SnapshotSlot::with_spares(Snap::default(), 2);
        let reader = slot.reader();
        let held = reader.latest();
        for n in 1..=100 {
            assert!(slot.publish(|s| fill_snap(s, n)));
        }
        assert_eq!(reader.latest().n, 100);
        assert_eq!(held.n, 0, "a held value is never updated in place");
        assert_eq!(slot.fallback_allocations(), 0, "a spare is always free");

        // Readers hold every value in the pool: publishing copies rather than waits.
        let mut hoard = vec![held];
        for n in 101..=110 {
            hoard.push(reader.latest());
            assert!(slot.publish(|s| fill_snap(s, n)));
            assert_eq!(reader.latest().n, n);
        }
        assert!(slot.fallback_allocations() > 0);
        assert_eq!(hoard[0].n, 0);
        for (held, n) in hoard[1..].iter().zip(100..) {
            assert_eq!(held.n, n, "held values stay as they were");
        }
        // Once the readers let go, the pool is reused again.
        drop(hoard);
        let fallbacks = slot.fallback_allocations();
        for n in 111..=200 {
            assert!(slot.publish(|s| fill_snap(s, n)));
            drop(reader.latest());
        }
        assert_eq!(slot.fallback_allocations(), fallbacks);
    }

    #[test]
    fn a_reader_holding_the_lock_defers_the_swap_without_waiting() {
        let mut slot = SnapshotSlot::new(Snap::default());
        let reader = slot.reader();
        assert!(slot.publish(|s| fill_snap(s, 1)));
        let shared = Arc::clone(&reader.shared);
        let busy = lock(&shared.current);
        assert!(!slot.publish(|s| fill_snap(s, 2)));
        assert!(
            !slot.publish(|s| fill_snap(s, 3)),
            "updates the pending value"
        );
        assert!(slot.is_pending());
        assert_eq!(
            slot.spares.len(),
            SNAPSHOT_SPARES - 1,
            "one value is pending"
        );
        assert!(!slot.flush());
        drop(busy);
        assert_eq!(reader.latest().n, 1);
        assert!(slot.flush());
        assert_eq!(reader.latest().n, 3);
        assert!(!slot.is_pending());
        assert_eq!((slot.deferred(), reader.deferred()), (3, 3));
        assert_eq!(slot.spares.len(), SNAPSHOT_SPARES);
        assert!(slot.publish(|s| fill_snap(s, 4)));
        assert_eq!(reader.latest().n, 4);
        assert_eq!(reader.version(), 3);
    }

    #[test]
    fn snapshot_readers_on_other_threads_see_whole_values_in_order() {
        let mut slot = SnapshotSlot::new(Snap::default());
        let reader = slot.reader();
        let done = AtomicBool::new(false);
        std::thread::scope(|s| {
            for _ in 0..2 {
                let reader = reader.clone();
                let done = &done;
                s.spawn(move || {
                    let mut last = 0;
                    while !done.load(Ordering::Acquire) {
                        let snap = reader.latest();
                        assert!(snap.n >= last, "went back from {last} to {}", snap.n);
                        assert_eq!(snap.items.len() as u64, snap.n % 8);
                        last = snap.n;
                    }
                });
            }
            for n in 1..=20_000 {
                slot.publish(|s| fill_snap(s, n));
            }
            while !slot.flush() {
                std::thread::yield_now();
            }
            done.store(true, Ordering::Release);
        });
        assert_eq!(reader.latest().n, 20_000);
    }

    #[test]
    fn a_failure_followed_by_chunks_is_still_delivered() {
        let chunks = Latest::new();
        let failures = FailureQueue::new(4);
        assert!(failures.push("NaN in the chunk".to_owned()));
        chunks.put(1);
        chunks.put(2);
        assert_eq!(failures.try_pop().as_deref(), Some("NaN in the chunk"));
        assert_eq!(chunks.try_take(), Some(2));
        assert_eq!(failures.try_pop(), None);
    }

    #[test]
    fn failures_come_out_in_order_and_a_full_queue_counts_drops() {
        let failures = FailureQueue::new(2);
        assert!(failures.is_empty());
        assert!(failures.push("a".to_owned()));
        assert!(failures.push("b".to_owned()));
        assert!(
            !failures.push("c".to_owned()),
            "full: the newest is dropped"
        );
        assert_eq!((failures.len(), failures.dropped()), (2, 1));
        assert_eq!(
            failures.try_pop().as_deref(),
            Some("a"),
            "the oldest stayed"
        );
        assert!(failures.push("d".to_owned()));
        assert_eq!(failures.try_pop().as_deref(), Some("b"));
        assert_eq!(failures.try_pop().as_deref(), Some("d"));
        assert_eq!(failures.try_pop(), None);
        assert_eq!(failures.dropped(), 1);
    }

    #[test]
    fn taking_a_failure_never_waits_for_a_producer() {
        let failures = FailureQueue::new(4);
        failures.push("decode error".to_owned());
        {
            let _producer = lock(&failures.queue);
            assert_eq!(failures.try_pop(), None, "left for the next tick");
        }
        assert_eq!(failures.try_pop().as_deref(), Some("decode error"));
    }

    #[test]
    fn failures_from_many_producers_all_arrive_each_in_order() {
        let failures = FailureQueue::new(64);
        std::thread::scope(|s| {
            for producer in 0..4 {
                let failures = &failures;
                s.spawn(move || {
                    for i in 0..10 {
                        failures.push(format!("{producer} {i}"));
                    }
                });
            }
        });
        let mut next = [0; 4];
        while let Some(failure) = failures.try_pop() {
            let (producer, i) = failure.split_once(' ').unwrap_or_default();
            let producer: usize = producer.parse().unwrap_or(99);
            assert_eq!(i.parse(), Ok(next[producer]), "{failure}");
            next[producer] += 1;
        }
        assert_eq!(next, [10; 4]);
        assert_eq!(failures.dropped(), 0);
    }
}
