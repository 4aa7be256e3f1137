# Every target creates or reuses .venv itself: a fresh clone needs nothing but Python 3.11+ and make.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test test-long lint typecheck bench faults soak data data-nominal train train-ablation eval closed-loop wind-down tune live-eval sim venv clean install-udev

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(BIN)/goatd demo

lint: $(STAMP)
	$(BIN)/ruff check goatd drivers policy bench tests benchmarks
	$(BIN)/lint-imports
	$(BIN)/ruff format --check goatd drivers policy bench tests benchmarks

typecheck: $(STAMP)
	$(BIN)/mypy

# The timing-sensitive suite runs alone; the physics runs then share every core among themselves, for one
# simulated minute of every scenario (about 6 minutes on 2 cores). make test-long runs the full ten.
test: lint typecheck
	$(BIN)/python -m pytest -q -m "not long"
	GOATD_STABILITY_S=60 $(BIN)/python -m pytest -q -m long -n auto

# Every scenario for ten simulated minutes (the simulator's stability criterion): about 13 minutes on 2 cores.
test-long: $(STAMP)
	GOATD_STABILITY_S=600 $(BIN)/python -m pytest -q -m long -n auto

# The fault matrix: every fault injected into goatd run on goatd sim, a fresh pair per fault (about 4 minutes a
# round); reports/faults/ and the README's table. FAULT_RUNS=3: three rounds, each cell with its spread.
# --strict: exit 1 on a missed row.
FAULT_RUNS ?= 1
faults: $(STAMP)
	$(BIN)/python -m bench.faults --runs $(FAULT_RUNS)

# One hour at 100 Hz with a fault every few seconds: memory growth, overruns, recovery (reports/soak/).
soak: $(STAMP)
	$(BIN)/python -m bench.soak --minutes 60

bench: $(STAMP)
	$(BIN)/python -m benchmarks

# Simulated training and held-out data (bench/mixes/randomised.yaml: the paper's mix with every run randomised,
# closed-loop teleoperation, and the held-out split with the unforeseen faults) into data/sim/; about 15 minutes
# on 2 cores. make data-nominal makes the paper's mix alone (bench/mixes/default.yaml) in about 6.
data: $(STAMP)
	$(BIN)/goatd data --mix randomised --out data/sim

data-nominal: $(STAMP)
	$(BIN)/goatd data --mix default --out data/sim_nominal

# The shipped estimator (policy/goat_estimator.pt) from make data's output by DAgger: round 0 on data/sim's
# training runs, then DAGGER_ROUNDS rounds of rollouts (bench/mixes/rollouts.yaml, the daemon's PID driving on the
# previous round's estimator) added to the training set; its held-out figures written into its metadata. About
# 15 minutes for round 0 and one round on 2 cores.
DAGGER_ROUNDS ?= 1
DAGGER := data/dagger
TRAIN_SETS := --data data/sim
train: $(STAMP)
	$(BIN)/goatd train $(TRAIN_SETS) --patience 20 --out $(DAGGER)/round0.pt
	@sets="$(TRAIN_SETS)"; for r in $$(seq 1 $(DAGGER_ROUNDS)); do \
	  $(BIN)/goatd data --mix rollouts --estimator $(DAGGER)/round$$((r - 1)).pt --out $(DAGGER)/rollouts$$r || exit 1; \
	  sets="$$sets --data $(DAGGER)/rollouts$$r"; \
	  $(BIN)/goatd train $$sets --patience 20 --out $(DAGGER)/round$$r.pt || exit 1; \
	done
	cp $(DAGGER)/round$(DAGGER_ROUNDS).pt policy/goat_estimator.pt
	$(BIN)/goatd eval --model policy/goat_estimator.pt --data data/sim --out reports/eval --embed-metrics

# The same network without the belief encoder's gate, on the same data as make train's last round, for the
# ablation in the evaluation (its unforeseen tendon faults above all).
train-ablation: $(STAMP)
	$(BIN)/goatd train $(TRAIN_SETS) $$(for r in $$(seq 1 $(DAGGER_ROUNDS)); do echo --data $(DAGGER)/rollouts$$r; done) --patience 20 --ungated --out policy/goat_estimator_ungated.pt

# Table I on the held-out split: the estimator, the ablation and the classical baseline, with plots.
eval: $(STAMP)
	$(BIN)/goatd eval --model policy/goat_estimator.pt --ablation policy/goat_estimator_ungated.pt --data data/sim --out reports/eval --embed-metrics

# The paper's closed-loop experiments (yaw tracking with fixed / estimated W, without the PID and with its paper
# and tuned profiles; two broken wheels open loop, closed loop with either profile and with heading hold, up to
# 40 s each): the real daemon driving fresh simulated robots, 3 noise seeds, about 14 minutes on 2 cores, into
# reports/closed_loop/. Exits 0 with targets missed (the report says which); --strict exits 1 instead.
closed-loop: $(STAMP)
	$(BIN)/python -m bench.closed_loop --seeds 1 2 3 --out reports/closed_loop

# The paper profile's wind-down alpha, calibrated on the paper's yaw result (bench/wind_down.py): the yaw experiment
# with the paper's gains and six alphas, and the turn's tail for three cases, 3 seeds, about 13 minutes on 2 cores,
# into reports/closed_loop/wind_down.*.
wind-down: $(STAMP)
	$(BIN)/python -m bench.wind_down --seeds 1 2 3 --out reports/closed_loop

# A seeded tuning run of the yaw loop's gains on the closed-loop experiments (bench/tune.py): about 16 scored
# candidate-seed pairs, each a yaw-tracking and a broken-wheel run, about 15 minutes on 2 cores, into
# reports/tune/; it prints the winner for goatd/control/gains.py's tuned profile.
tune: $(STAMP)
	$(BIN)/python -m bench.tune --seeds 1 2 3 --search-seed 0 --out reports/tune

# The estimator measured live: goatd run on goatd sim through a scripted drive (yaw in place, straight, a knock,
# a broken wheel, a morph), scored per segment against the simulated motion capture, 3 seeds, into reports/live/.
# Exits 0 with targets missed (the report says which); python -m bench.live_eval --strict exits 1 instead.
live-eval: $(STAMP)
	$(BIN)/python -m bench.live_eval --seeds 1 2 3 --out reports/live

# The simulated robot alone, in real time on two pseudo-terminals, for a daemon or goatd probe to open.
sim: $(STAMP)
	$(BIN)/goatd sim

# On the robot (root): stable /dev/dynamixel and /dev/imu names, and the FTDI latency timer at 1 ms.
install-udev:
	install -m 0644 systemd/99-goat-serial.rules /etc/udev/rules.d/99-goat-serial.rules
	udevadm control --reload-rules
	udevadm trigger --subsystem-match=tty

# On the robot (root, from a clone, network for pip): the goatd system user (in dialout), a fresh copy of the
# source in /opt/goatd/src installed (not editable) into /opt/goatd/.venv (the unit runs /opt/goatd/.venv/bin/goatd),
# the config in /etc/goatd (an existing one is kept, and checked), the udev rules, the unit; then enable it.
# Start with: systemctl start goatd; follow with: journalctl -u goatd -f.
.PHONY: install-service
install-service: install-udev
	getent group dialout >/dev/null
	id -u goatd >/dev/null 2>&1 || useradd --system --user-group --home-dir /var/lib/goatd --no-create-home --shell /usr/sbin/nologin goatd
	usermod -a -G dialout goatd
	rm -rf /opt/goatd/src
	install -d -m 0755 /opt/goatd/src
	cp -r pyproject.toml README.md goatd drivers policy bench config systemd /opt/goatd/src/
	test -x /opt/goatd/.venv/bin/python || $(PYTHON) -m venv /opt/goatd/.venv
	/opt/goatd/.venv/bin/python -m pip install --quiet /opt/goatd/src
	install -d -m 0750 -o root -g goatd /etc/goatd
	test -e /etc/goatd/goatd.yaml || install -m 0640 -o root -g goatd config/goatd.yaml /etc/goatd/goatd.yaml
	/opt/goatd/.venv/bin/goatd check-config /etc/goatd/goatd.yaml >/dev/null
	# The robot's mutual-TLS credentials, once (README, Security); move /etc/goatd/keys/ca.key off the robot after.
	test -e /etc/goatd/keys/robot.pem || /opt/goatd/.venv/bin/goatd keys --out /etc/goatd/keys --group goatd \
		--robot "$$(/opt/goatd/.venv/bin/python -c 'from goatd.daemon import config; print(config.load("/etc/goatd/goatd.yaml").robot.id)')"
	install -m 0644 systemd/goatd.service /etc/systemd/system/goatd.service
	# The ROS 2 / Foxglove bridge is installed, not enabled: systemctl enable --now goatd-bridge.
	install -m 0644 systemd/goatd-bridge.service /etc/systemd/system/goatd-bridge.service
	systemctl daemon-reload
	systemctl enable goatd.service

# The Raspberry Pi 5 install (docs/raspberry-pi.md) in an emulated Debian bookworm arm64 root (debootstrap and
# qemu-user-static, or proot; root and network for apt and pip), then the shipped estimator loaded and goatd run
# ticking against goatd fake motors and fake imu. Not part of make test; see docs/raspberry-pi.md for its duration.
.PHONY: pi-check
pi-check:
	bash deploy/pi-check.sh

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
