# Every target works on a fresh clone with only Python 3.11 present.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: install install-rl test test-fast lint bench run reproduce headline fair-headline baselines clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev,bench]'
	touch $(STAMP)

# The deep-RL baselines' extra (torch CPU build and stable-baselines3), on top of install.
RL_STAMP := $(VENV)/.installed-rl
install-rl: $(RL_STAMP)

$(RL_STAMP): $(STAMP)
	$(BIN)/pip install --quiet -e '.[dev,bench,rl]'
	touch $(RL_STAMP)

# Every test. test-fast leaves out the ones marked slow (80 s on an idle 2-core machine):
# run it after every edit, and make test before a commit that others build on.
test: install
	$(BIN)/python -m pytest -q

test-fast: install
	$(BIN)/python -m pytest -q -m "not slow"

# Style (ruff), the import layers and no cycles (import-linter, contracts in pyproject.toml),
# and types in basic mode on the package (mypy).
lint: install
	$(BIN)/ruff check soarbench tests benchmarks scripts
	$(BIN)/lint-imports
	$(BIN)/mypy

# The main job: the paper's five agents x 2 seeds x 10 short episodes, then the report.
RUNS   ?= runs
AGENTS ?= egp_full,igp_full,egp_greedy,sparse_egp,epsilon_greedy
run: install
	$(BIN)/soarbench train agent=$(AGENTS) seed=0..1 experiment=demo runs_dir=$(RUNS)
	$(BIN)/soarbench report $(RUNS) --out report

# The paper protocol (paper section 8): five learners and two reference policies x 10 seeds x 50
# episodes on both cores, then the report into docs/results with the provenance of the run.
# Seed is the outer loop, so an interrupted protocol has whole seeds done; rerun to resume.
REPRO_RUNS   ?= runs/paper
RESULTS      ?= docs/results
REPRO_AGENTS ?= egp_full,igp_full,egp_greedy,sparse_egp,epsilon_greedy,random,expert
reproduce: install
	@start=$$(date +%s); \
	$(BIN)/soarbench train seed=0..9 agent=$(REPRO_AGENTS) runs_dir=$(REPRO_RUNS) || exit $$?; \
	end=$$(date +%s); \
	$(BIN)/soarbench report $(REPRO_RUNS) --out $(RESULTS) || exit $$?; \
	$(BIN)/python -m soarbench.provenance --out $(RESULTS)/RUN.md --wall-s $$((end - start)) \
	  --command "make reproduce" --runs $(REPRO_RUNS)

# The headline comparison on 20 trials: egp_full and epsilon_greedy x seeds 0-19 (seeds 0-9 are
# the protocol's own runs, found by their config hash), then the report, whose claims rows pair the
# trials by seed (mean difference, 95 % t interval, against 0 and the paper's +17.4 successes).
HEADLINE_OUT ?= docs/results/headline
headline: install
	$(BIN)/soarbench train seed=0..19 agent=egp_full,epsilon_greedy runs_dir=$(REPRO_RUNS)
	$(BIN)/soarbench report $(REPRO_RUNS) --out $(HEADLINE_OUT)

# The fair test's headline, protocol (b) (docs/tuning/fair_test.md): each learner at the settings
# its own equal-budget search chose under gp=round4 (alpha and gamma pinned: the defaults moved to
# protocol (a)'s since), 20 trials each, paired by seed in the report's claims rows. About 25 min
# on 2 cores.
FAIR_RUNS ?= runs/fair/b
FAIR_OUT  ?= docs/results/fair_b
fair-headline: install
	$(BIN)/soarbench train agent=egp_full gp=round4 agent.alpha=0.5 agent.gamma=0.9 seed=0..19 \
	  runs_dir=$(FAIR_RUNS)
	$(BIN)/soarbench train agent=epsilon_greedy gp=round4 agent.alpha=0.8 agent.gamma=0.9 \
	  gp.noise_var=2930.1585969019425 seed=0..19 runs_dir=$(FAIR_RUNS)
	$(BIN)/soarbench report $(FAIR_RUNS) --out $(FAIR_OUT)

# Beyond the paper: the deep-RL baselines (PPO at 200k steps, DQN at 100k: the presets' budgets,
# untuned SB3 defaults) x 10 seeds and the three constant policies on the protocol's starts,
# beside the protocol's runs in the same runs dir (found by config hash: run make reproduce first
# for the GP curves), then the report with its baselines section into docs/results/baselines.
# 25 min on 2 idle cores of an AMD EPYC (README, Deep-RL baselines, "Sizing").
BASELINES_OUT ?= docs/results/baselines
CONSTANTS     ?= constant_straight,constant_straight_up,constant_turn_up
baselines: install-rl
	@start=$$(date +%s); \
	$(BIN)/soarbench train seed=0..9 agent=$(CONSTANTS) runs_dir=$(REPRO_RUNS) || exit $$?; \
	$(BIN)/soarbench train seed=0..9 agent=ppo runs_dir=$(REPRO_RUNS) || exit $$?; \
	$(BIN)/soarbench train seed=0..9 agent=dqn runs_dir=$(REPRO_RUNS) || exit $$?; \
	end=$$(date +%s); \
	$(BIN)/soarbench report $(REPRO_RUNS) --out $(BASELINES_OUT) || exit $$?; \
	$(BIN)/python -m soarbench.provenance --out $(BASELINES_OUT)/RUN.md --wall-s $$((end - start)) \
	  --command "make baselines" --runs $(REPRO_RUNS)

bench: install
	$(BIN)/python -m benchmarks.run_all docs/bench

clean:
	rm -rf $(VENV) build *.egg-info
