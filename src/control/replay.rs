//! The replay buffer: every transition (s, a, r, s', terminal) of the run, never overwritten (the
//! paper's capacity is the run's length), sampled uniformly with replacement.
//!
//! On disk it is append-only (`replay.bin`, little-endian f32 rows): a checkpoint appends the rows
//! added since the last one and records the count, so a resume reads back exactly those rows and
//! drops any written after.

use std::fs::{File, OpenOptions};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Tensor};

/// Values in the buffer's (and the networks') precision.
pub fn to_f32(values: &[f64]) -> Vec<f32> {
    values.iter().map(|&x| x as f32).collect()
}

/// A sampled batch as tensors: observations [B, n], actions [B, k], rewards [B], next
/// observations [B, n], terminal flags [B] (1 when the episode ended by termination).
#[derive(Debug)]
pub struct Batch {
    pub observation: Tensor,
    pub action: Tensor,
    pub reward: Tensor,
    pub next_observation: Tensor,
    pub terminal: Tensor,
}

#[derive(Debug)]
pub struct Replay {
    observations: usize,
    actions: usize,
    rows: Vec<f32>,
    /// Rows already in the file.
    saved: usize,
}

impl Replay {
    pub fn new(observations: usize, actions: usize) -> Self {
        Replay {
            observations,
            actions,
            rows: Vec::new(),
            saved: 0,
        }
    }

    fn width(&self) -> usize {
        2 * self.observations + self.actions + 2
    }

    pub fn len(&self) -> usize {
        self.rows.len() / self.width()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    pub fn push(
        &mut self,
        observation: &[f32],
        action: &[f32],
        reward: f32,
        next_observation: &[f32],
        terminal: bool,
    ) {
        debug_assert_eq!(observation.len(), self.observations);
        debug_assert_eq!(action.len(), self.actions);
        self.rows.extend_from_slice(observation);
        self.rows.extend_from_slice(action);
        self.rows.push(reward);
        self.rows.extend_from_slice(next_observation);
        self.rows.push(if terminal { 1.0 } else { 0.0 });
    }

    /// `size` transitions drawn uniformly with replacement.
    pub fn sample(&self, size: usize, rng: &mut ChaCha8Rng, device: Device) -> Batch {
        let (n, k, width) = (self.observations, self.actions, self.width());
        let len = self.len();
        let mut observation = Vec::with_capacity(size * n);
        let mut action = Vec::with_capacity(size * k);
        let mut reward = Vec::with_capacity(size);
        let mut next_observation = Vec::with_capacity(size * n);
        let mut terminal = Vec::with_capacity(size);
        for _ in 0..size {
            let i = rng.gen_range(0..len);
            let row = &self.rows[i * width..(i + 1) * width];
            observation.extend_from_slice(&row[..n]);
            action.extend_from_slice(&row[n..n + k]);
            reward.push(row[n + k]);
            next_observation.extend_from_slice(&row[n + k + 1..2 * n + k + 1]);
            terminal.push(row[2 * n + k + 1]);
        }
        let b = size as i64;
        let tensor =
            |v: Vec<f32>, shape: &[i64]| Tensor::from_slice(&v).view(shape).to_device(device);
        Batch {
            observation: tensor(observation, &[b, n as i64]),
            action: tensor(action, &[b, k as i64]),
            reward: tensor(reward, &[b]),
            next_observation: tensor(next_observation, &[b, n as i64]),
            terminal: tensor(terminal, &[b]),
        }
    }

    /// Appends the rows added since the last save to `path` (created when missing).
    pub fn save(&mut self, path: &Path) -> std::io::Result<()> {
        let width = self.width();
        let file = OpenOptions::new().create(true).append(true).open(path)?;
        let mut out = BufWriter::new(file);
        for value in &self.rows[self.saved * width..] {
            out.write_all(&value.to_le_bytes())?;
        }
        out.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        self.saved = self.len();
        Ok(())
    }

    /// The first `rows` transitions of `path`; the file is cut back to them (rows appended after the
    /// checkpoint that counted them belong to iterations that will be redone).
    pub fn load(
        path: &Path,
        observations: usize,
        actions: usize,
        rows: usize,
    ) -> std::io::Result<Self> {
        let mut replay = Replay::new(observations, actions);
        let values = rows * replay.width();
        let bytes = (values * 4) as u64;
        let file = OpenOptions::new().read(true).write(true).open(path)?;
        let available = file.metadata()?.len();
        if available < bytes {
            return Err(std::io::Error::new(
                std::io::ErrorKind::UnexpectedEof,
                format!(
                    "{} holds {available} bytes, the checkpoint counts {rows} transitions ({bytes} bytes)",
                    path.display()
                ),
            ));
        }
        file.set_len(bytes)?;
        let mut reader = BufReader::new(File::open(path)?);
        let mut buffer = [0u8; 4];
        replay.rows.reserve(values);
        for _ in 0..values {
            reader.read_exact(&mut buffer)?;
            replay.rows.push(f32::from_le_bytes(buffer));
        }
        replay.saved = rows;
        Ok(replay)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn filled(count: usize) -> Replay {
        let mut replay = Replay::new(2, 1);
        for i in 0..count {
            let x = i as f32;
            replay.push(
                &[x, -x],
                &[x / 10.0],
                x * 2.0,
                &[x + 1.0, -x - 1.0],
                i % 5 == 4,
            );
        }
        replay
    }

    #[test]
    fn samples_whole_transitions() {
        let replay = filled(10);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let batch = replay.sample(64, &mut rng, Device::Cpu);
        let obs = Vec::<f32>::try_from(batch.observation.select(1, 0)).unwrap();
        let act = Vec::<f32>::try_from(batch.action.select(1, 0)).unwrap();
        let rew = Vec::<f32>::try_from(&batch.reward).unwrap();
        let next = Vec::<f32>::try_from(batch.next_observation.select(1, 1)).unwrap();
        let term = Vec::<f32>::try_from(&batch.terminal).unwrap();
        for i in 0..64 {
            let x = obs[i];
            assert_eq!(act[i], x / 10.0);
            assert_eq!(rew[i], x * 2.0);
            assert_eq!(next[i], -x - 1.0);
            assert_eq!(term[i], if x as usize % 5 == 4 { 1.0 } else { 0.0 });
        }
        // With replacement: 64 draws out of 10 rows repeat some.
        let mut distinct = obs.clone();
        distinct.sort_by(f32::total_cmp);
        distinct.dedup();
        assert!(distinct.len() <= 10);
    }

    /// Saves append; a load at a checkpoint's count reads those rows and cuts the rest off the file.
    #[test]
    fn saves_append_and_loads_cut_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.bin");
        let mut replay = filled(3);
        replay.save(&path).unwrap();
        for i in 3..7 {
            let x = i as f32;
            replay.push(&[x, -x], &[x / 10.0], x * 2.0, &[x + 1.0, -x - 1.0], false);
        }
        replay.save(&path).unwrap();
        let loaded = Replay::load(&path, 2, 1, 5).unwrap();
        assert_eq!(loaded.len(), 5);
        assert_eq!(loaded.rows[..], replay.rows[..5 * replay.width()]);
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 5 * 7 * 4);
        assert!(Replay::load(&path, 2, 1, 6).is_err());
    }
}
