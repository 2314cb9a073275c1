"""Plot the alignment errors of scripts/bench_sync.sh: mean and p95 |error| vs SNR."""

import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

with open(sys.argv[1]) as fh:
    rows = list(csv.DictReader(fh, delimiter="\t"))
fig, ax = plt.subplots(figsize=(6, 3.6))
labels = {
    "synthetic_clap": "synthetic clap (clap + GCC-PHAT)",
    "gopro_aac_cut": "GoPro AAC cut (GCC-PHAT)",
}
for kind, style in [("synthetic_clap", "o-"), ("gopro_aac_cut", "s-")]:
    r = [x for x in rows if x["kind"] == kind]
    if not r:
        continue
    snr = [float(x["snr_db"]) for x in r]
    ax.plot(
        snr, [float(x["mean_abs_ms"]) for x in r], style, label=labels[kind] + " mean"
    )
    ax.plot(
        snr,
        [float(x["p95_abs_ms"]) for x in r],
        style,
        alpha=0.4,
        label=labels[kind] + " p95",
    )
ax.axhline(2.0, color="red", lw=0.8, ls="--", label="2 ms requirement")
ax.set_yscale("log")
ax.set_xlabel("SNR (dB)")
ax.set_ylabel("|offset error| (ms)")
ax.invert_xaxis()
ax.set_title("ipet sync: audio alignment error at 16 kHz")
ax.legend(fontsize=7)
fig.tight_layout()
fig.savefig(sys.argv[2], dpi=120)
print("wrote", sys.argv[2])
