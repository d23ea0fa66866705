#!/usr/bin/env bash
# Every number in docs/reproduction.md, from scratch (about 2.5 h on 2 cores, plus
# ~5 min to generate the 8 benchmark scenes on first use). RESULTS defaults to ./results.
set -euo pipefail
R=${RESULTS:-results}
M=pomp,pomp-be,pomp-pd,pomp-be-pd,random

# 1. calibrations (non-benchmark scenes; the shipped files were made this way)
for d in gt sim tdid; do
  avskit detectors calibrate --detector $d --scenes easy-13,medium-23,hard-33 --max-frames 150 --out "$R/calib/$d.json"
done

# 2. tuning PD's exit confidence on other non-benchmark scenes (sim)
python benchmarks/tune_pd.py --scenes easy-14,medium-24,hard-34 --detector sim --methods pomp,pomp-pd,pomp-be-pd --max-episodes 30 \
    --grid termination.confidence=0.99,0.999,0.9999 | tee "$R/tune_sim.txt"
python benchmarks/tune_pd.py --scenes easy-14,medium-24,hard-34 --detector sim --methods pomp-pd --max-episodes 30 --grid termination.scores=false \
    --grid termination.confidence=0.5,0.8,0.95,0.99,0.999,0.9999 | tee "$R/tune_sim_noscores.txt"

#    and for tdid (repeats x confidence)
python benchmarks/tune_pd.py --scenes easy-14,medium-24,hard-34 --detector tdid --methods pomp,pomp-pd,pomp-be-pd --max-episodes 30 \
    --grid termination.repeats=sticky,sticky-both --grid termination.confidence=0.99,0.999 | tee "$R/tune_tdid.txt"

# 3. the benchmark: 8 scenes, every target x its AVDB starts, five methods, three detectors
for d in gt sim; do
  avskit eval --scenes benchmark --methods $M --detector $d --out "$R/$d" --plots
done
avskit eval --scenes benchmark --methods $M --detector tdid --out "$R/tdid" --plots
#    tdid with the PD setting chosen on the tuning scenes (step 2)
avskit eval --scenes benchmark --methods $M --detector tdid -o termination.repeats=sticky-both \
    -o termination.confidence=0.99 --out "$R/tdid-tuned" --plots

# 4. ablations named in the report
#    the paper's POMP without our recovery from particle deprivation
for d in gt sim tdid; do
  avskit eval --scenes benchmark --methods pomp,pomp-be --detector $d -o belief.recovery=initial --out "$R/$d-recovery-initial"
done
#    PD's likelihood: the paper's literal F1 rule (no deadline), beside the derived model
avskit eval --scenes benchmark --methods pomp-pd --detector tdid \
    -o termination.model=paper -o termination.deadline=0 --out "$R/tdid-pd-paper"
avskit eval --scenes benchmark --methods pomp-pd --detector sim \
    -o termination.model=paper -o termination.deadline=0 --out "$R/sim-pd-paper"

# 5. the claims, with paired standard errors
python benchmarks/claims.py "$R/gt" "$R/sim" "$R/tdid" "$R/tdid-tuned"
