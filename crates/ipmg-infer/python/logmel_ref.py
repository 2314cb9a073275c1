"""numpy reference of the log-mel front end (librosa definition: center=True constant pad,
periodic Hann, |STFT|^2, Slaney mel filterbank with Slaney norm, natural log of max(., 1e-10)).
Writes a test signal (16 kHz tone sweep + noise, 1.3 s) and its features for the Rust parity test."""
import sys
import numpy as np


def hz_to_mel(f):
    f = np.asarray(f, float)
    logstep = np.log(6.4) / 27.0
    return np.where(f >= 1000.0, 15.0 + np.log(np.maximum(f, 1e-12) / 1000.0) / logstep, f * 3.0 / 200.0)


def mel_to_hz(m):
    m = np.asarray(m, float)
    logstep = np.log(6.4) / 27.0
    return np.where(m >= 15.0, 1000.0 * np.exp(logstep * (m - 15.0)), m * 200.0 / 3.0)


def filterbank(sr, n_fft, n_mels, fmin, fmax):
    freqs = np.arange(n_fft // 2 + 1) * sr / n_fft
    edges = mel_to_hz(np.linspace(hz_to_mel(fmin), hz_to_mel(fmax), n_mels + 2))
    w = np.zeros((n_mels, len(freqs)))
    for i in range(n_mels):
        lo, c, hi = edges[i:i + 3]
        w[i] = np.maximum(0, np.minimum((freqs - lo) / (c - lo), (hi - freqs) / (hi - c))) * 2.0 / (hi - lo)
    return w


def log_mel(y, sr, n_fft=400, hop=160, n_mels=80, fmin=0.0, fmax=8000.0):
    y = np.pad(np.asarray(y, float), n_fft // 2)
    frames = 1 + (len(y) - n_fft) // hop
    win = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n_fft) / n_fft)
    idx = np.arange(n_fft)[None] + hop * np.arange(frames)[:, None]
    spec = np.abs(np.fft.rfft(y[idx] * win, axis=1)) ** 2
    return np.log(np.maximum(spec @ filterbank(sr, n_fft, n_mels, fmin, fmax).T, 1e-10))


if __name__ == "__main__":
    sr = 16000
    t = np.arange(int(1.3 * sr)) / sr
    rng = np.random.default_rng(5)
    y = (0.4 * np.sin(2 * np.pi * (200 + 1500 * t) * t) + 0.05 * rng.normal(size=t.size)).astype(np.float32)
    np.savez(sys.argv[1], signal=y, log_mel=log_mel(y, sr).astype(np.float32))
