# minirl: `make book` builds the course, `make test` tests it. Both create the virtual
# environment from environment.txt on first use and reuse it afterwards.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
CHAPTER_TESTS := build/chapter-tests

.PHONY: help venv test unit chapters book results check-book videos lint bench clean sweep check-results check walk hardcore-transfer

# make sweep ALGOS="sac td3" SEEDS="0 1 2 3 4" [VARIANT=name] [SWEEP_ARGS="--episodes 500"]
ALGOS ?= random ddpg td3 sac ppo
SEEDS ?= 0-4
VARIANT ?=
SWEEP_ARGS ?=
comma := ,
empty :=
space := $(empty) $(empty)

help:
	@echo "Build and test"
	@echo "  make book          build the course into book/_build/html (runs the chapters, cached)"
	@echo "  make test          unit tests, then every chapter run by nbval with fast parameters"
	@echo "  make unit          the unit tests alone (TEST_JOBS=1: one process)"
	@echo "  make chapters      every chapter run by nbval with fast parameters, alone"
	@echo "  make check ALGO=td3  one agent's tests and its chapter (fast parameters): the loop after an edit"
	@echo "  make results       rebuild the results part alone from results/ into $(RESULTS_BOOK)/_build/html"
	@echo "  make check-book    open every built page in headless Chromium: math typeset, media load, no errors, offline"
	@echo "  make lint          ruff over the package, tests and chapters"
	@echo "  make clean         remove build outputs (keeps .venv and runs/)"
	@echo "Train and reproduce"
	@echo "  make walk ALGO=td3 [SEED=1]  train the quick preset until it walks (mean return 300), evaluate, render its video"
	@echo "  make sweep         train and evaluate ALGOS x SEEDS into results/ (skips finished runs)"
	@echo "  make check-results rerun the first 20 episodes of every committed seed 0 and compare"
	@echo "  make videos        render the committed agents' videos into results/videos/ (commit them)"
	@echo "  make hardcore-transfer  evaluate the committed standard-walker agents on BipedalWalkerHardcore-v3"
	@echo "  make bench         throughput of minirl against Stable-Baselines3 (installs SB3 into .venv), each speed mechanism, the CPU settings, TQC against SAC, the quick settings"
	@echo "Environment"
	@echo "  make venv          create .venv from environment.txt and install minirl (the other targets do it on first use)"
	@echo "  make install-venv  reinstall .venv unconditionally"

venv: $(STAMP)

# A .venv that is a symbolic link is another checkout's (a git worktree sharing it): it is left
# as it is, so that a worktree never reinstalls the shared minirl from its own sources.
$(STAMP): environment.txt pyproject.toml
	@if [ -L $(VENV) ]; then echo "make: $(VENV) is a link to a shared environment; not reinstalling it"; exit 0; fi; \
	$(MAKE) --no-print-directory install-venv

.PHONY: install-venv
install-venv:
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r environment.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $(STAMP)

test: unit chapters

# Tests run on every core (pytest-xdist), each test file in one worker: the files' shared
# fixtures are built once, and their tests run in order. TEST_JOBS=1 runs them in this process.
TEST_JOBS ?= auto
PARALLEL = $(if $(filter 1,$(TEST_JOBS)),,-n $(TEST_JOBS) --dist loadfile)

unit: $(STAMP)
	$(BIN)/python -m pytest $(PARALLEL) --durations=12 tests

# The quick loop after editing one agent (src/minirl/$(ALGO).py): its tests (tests/test_$(ALGO).py:
# one per idea of the algorithm, then a short learning test on Pendulum) and its chapter with fast
# parameters. Under two minutes on a laptop core.
AGENTS := ddpg td3 sac ppo tqc
ALGO ?=
check: $(STAMP)
	@case " $(AGENTS) " in *" $(ALGO) "*) ;; *) echo "minirl: error: make check needs ALGO=NAME, one of: $(AGENTS)" >&2; exit 2;; esac
	$(BIN)/python -m pytest -p no:cacheprovider tests/test_$(ALGO).py
	rm -rf build/check-$(ALGO)
	@# An agent without a chapter of its own (tqc) has its tests only.
	$(if $(wildcard chapters/*_$(ALGO).md),$(BIN)/python tests/prepare_chapters.py build/check-$(ALGO) $(wildcard chapters/*_$(ALGO).md) > /dev/null)
	$(if $(wildcard chapters/*_$(ALGO).md),$(BIN)/python -m pytest --nbval-lax -p no:cacheprovider build/check-$(ALGO))

# Each chapter is converted from MyST markdown to .ipynb with its fast parameters injected
# (tests/chapter_parameters/<chapter>.json), then executed by nbval: a cell that raises fails the target.
chapters: $(STAMP)
	rm -rf $(CHAPTER_TESTS)
	$(BIN)/python tests/prepare_chapters.py $(CHAPTER_TESTS)
	$(BIN)/python -m pytest $(PARALLEL) --nbval-lax --nbval-cell-timeout=900 -p no:cacheprovider $(CHAPTER_TESTS)

# book/build.py runs jupyter-book with warnings as errors, printing one line per chapter (its
# whole output goes to build/book.log, and is printed when the build fails).
# Chapters that read results/ are cached by their source; forget_stale_results.py drops them
# from the cache when the committed runs have changed since they ran.
book: $(STAMP)
	$(BIN)/python book/forget_stale_results.py
	$(BIN)/python book/build.py book

# Needs `make book` first; installs Debian's Chromium when it is missing. Screenshots of every
# page land in build/book-screenshots/.
check-book: $(STAMP)
	$(BIN)/python tests/check_book.py --html book/_build/html --out build/book-screenshots

# One deterministic episode of each committed seed-0 policy (and the random walker), as MP4s with
# JSON sidecars (weights' sha256, command, provenance); the chapters refuse outdated ones.
videos: $(STAMP)
	$(BIN)/python -m minirl.video

# The results part alone (the front page and the results chapter), executed afresh from results/
# without running any other chapter, so it takes seconds, not the whole book's time. Its links to
# other chapters are left unresolved there (plain text); `make book` builds the book with them.
# (`make book` re-executes the results chapter on every build too: its mystnb execution_mode is
# "force", since the runs it reads can change while its source does not.)
RESULTS_BOOK := build/results-book
results: $(STAMP)
	mkdir -p $(RESULTS_BOOK)
	printf 'format: jb-book\nroot: index\nchapters:\n  - file: chapters/07_results\n  - file: chapters/08_reproducing_the_report\n' > $(RESULTS_BOOK)/_toc.yml
	$(BIN)/python -c "import yaml; c = yaml.safe_load(open('book/_config.yml')); \
	  s = c['sphinx']['config']; s['suppress_warnings'] = s.get('suppress_warnings', []) + ['ref.doc', 'ref.ref', 'myst.xref_missing']; \
	  c['sphinx']['local_extensions'] = {k: '$(CURDIR)/book/' + v for k, v in c['sphinx'].get('local_extensions', {}).items()}; \
	  yaml.safe_dump(c, open('$(RESULTS_BOOK)/_config.yml', 'w'), allow_unicode=True)"
	$(BIN)/python book/build.py book --log build/results-book.log --toc $(CURDIR)/$(RESULTS_BOOK)/_toc.yml \
	  --config $(CURDIR)/$(RESULTS_BOOK)/_config.yml --path-output $(CURDIR)/$(RESULTS_BOOK) --all
	@echo "results part: $(RESULTS_BOOK)/_build/html/chapters/07_results.html"

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks chapters

# Stable-Baselines3 is the benchmark's peer only, so it is installed here, not in environment.txt.
bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -r benchmarks/requirements.txt
	$(BIN)/python benchmarks/throughput.py
	$(BIN)/python benchmarks/mechanisms.py
	$(BIN)/python benchmarks/cpu_settings.py
	$(BIN)/python benchmarks/tqc_cost.py
	$(BIN)/python benchmarks/quick.py

clean:
	rm -rf book/_build build .pytest_cache

sweep: $(STAMP)
	$(BIN)/minirl sweep $(subst $(space),$(comma),$(strip $(ALGOS))) --seeds $(subst $(space),$(comma),$(strip $(SEEDS))) $(if $(VARIANT),--variant $(VARIANT)) $(SWEEP_ARGS)

check-results: $(STAMP)
	$(BIN)/minirl check-results

# Train until it walks: the agent's `quick` preset (src/minirl/presets/$(ALGO).toml) on one seed,
# stopped once the mean return of the last 50 episodes reaches 300, then 100 evaluation episodes
# and a video of evaluation episode 0, all in runs/walk/$(ALGO)/seed$(SEED)/. Run it again after
# a Ctrl-C: it resumes the run, and skips what is done. Seed 1 by default: it repeats a committed
# quick agent that walked (our seed 0 did not within the 500,000-step cap; SEED=0 shows that one).
SEED ?= 1
WALK_RUN = runs/walk/$(ALGO)/seed$(SEED)
walk: $(STAMP)
	@case " $(AGENTS) " in *" $(ALGO) "*) ;; *) echo "minirl: error: make walk needs ALGO=NAME, one of: $(AGENTS)" >&2; exit 2;; esac
	@if [ -f $(WALK_RUN)/policy.safetensors ]; then echo "$(WALK_RUN): trained"; \
	elif [ -f $(WALK_RUN)/config.json ]; then $(BIN)/minirl train $(ALGO) --resume --run-dir $(WALK_RUN); \
	else $(BIN)/minirl train $(ALGO) --preset quick --seed $(SEED) --until-return 300 --run-dir $(WALK_RUN); fi
	test -f $(WALK_RUN)/eval.json || $(BIN)/minirl evaluate $(WALK_RUN)
	@# The video plays evaluation episode 0; the policy acts every action_repeat steps, as it was trained to.
	$(BIN)/python -c "import itertools, sys; from minirl.evaluation import load_run_policy; from minirl.video import render_episode; \
	  algo, config, policy = load_run_policy(sys.argv[1]); last, steps = [None], itertools.count(); \
	  act = lambda obs: (last.__setitem__(0, policy(obs)) or last[0]) if next(steps) % config.action_repeat == 0 else last[0]; \
	  print(sys.argv[2] + ': ' + render_episode(algo, act, sys.argv[2]).summary())" $(WALK_RUN) $(WALK_RUN)/walk.mp4

# The committed agents of the report's settings, trained on BipedalWalker-v3, evaluated on
# BipedalWalkerHardcore-v3 (the Hardcore chapter's first table), written to
# eval-BipedalWalkerHardcore-v3.json beside the run's eval.json. 20 deterministic episodes per
# agent, not 100: a walker stuck at an obstacle runs all 2000 steps, and 100 episodes of each of
# the 25 agents would be hours of CPU for a table whose point is that they fail. Agents already
# evaluated there are skipped, so a cut run of this target goes on where it stopped.
HARDCORE := BipedalWalkerHardcore-v3
TRANSFER_EPISODES ?= 20
# The agents of Table 1 (the report's settings, seeds 0-4), listed by the run-folder layout's owner.
TRANSFER_RUNS = $(BIN)/python -c "from minirl.rundir import committed_runs; print(*(k.path() for k in \
  committed_runs() if k.env_id == 'BipedalWalker-v3' and k.variant is None and k.seed < 5 and \
  k.algo in ('random', 'ddpg', 'td3', 'sac', 'ppo')))"
hardcore-transfer: $(STAMP)
	@for run in $$($(TRANSFER_RUNS)); do \
	  test -f $$run/eval-$(HARDCORE).json || $(BIN)/minirl evaluate $$run --env $(HARDCORE) --episodes $(TRANSFER_EPISODES) || exit $$?; \
	done
