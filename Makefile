# Two commands do all the set-up: `make reproduce` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
OUT    ?= results/paper

.PHONY: reproduce test test-slow test-faults bench train-deps train-ppo train-ppo-seeds train-residual-zero train-residual-j seeds compare clean
.PHONY: rllib-deps test-rllib clients-deps test-clients submissions leaderboard track-b-search track-b-learners track-b-submissions track-b-memory track-a-residuals track-a-residuals-j track-a-memory track-a-gate train-residual-j-mix track-a-mix-gate

$(VENV)/.core: pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	touch $@

# Torch CPU build first (the local wheel), so stable-baselines3 does not pull a CUDA build.
$(VENV)/.train: $(VENV)/.core
	$(PY) -m pip install -q "torch==2.13.0"
	$(PY) -m pip install -q -e ".[test,train,tune]"
	touch $@

reproduce: $(VENV)/.core
	$(PY) -m baselines.evaluate --scenario paper --out $(OUT)

# The numerical tests run a second time with NumPy's AVX-512 kernels switched off, so that one
# machine checks both the SIMD and the libm numbers (on an AVX2 machine the switch does nothing).
NUMERIC_TESTS := tests/control/test_controller_step.py tests/control/test_continuous.py \
                 tests/physics/test_dynamics.py tests/physics/test_simulator.py tests/physics/test_checks.py \
                 tests/control/test_laws.py tests/control/test_observers.py
NO_AVX512     := NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR"
test: $(VENV)/.train
	$(VENV)/bin/lint-imports --no-cache
	$(PY) -m pytest -q
	$(NO_AVX512) $(PY) -m pytest -q -p no:cacheprovider $(NUMERIC_TESTS)

test-slow: $(VENV)/.train
	$(PY) -m pytest -q -m slow

# The fault tier (tests/cli/test_fault_tier.py, test_attack_tier.py): kill -9 and resume, concurrent runs, bad --out, corrupt files, attacks.
test-faults: $(VENV)/.train
	$(PY) -m pytest -q -m faults

train-deps: $(VENV)/.train

# The measured PPO run of docs/rl.md (2 CPU cores), then the comparison against the baseline.
PPO_STEPS ?= 3000000
PPO_OUT   ?= runs/ppo_shared
# a second `make train-ppo` refuses the folder that holds the first run: PPO_FLAGS=--resume continues
# it (with a larger PPO_STEPS), PPO_FLAGS=--overwrite replaces it
PPO_FLAGS ?=
CMP_OUT   ?= results/compare
train-ppo: $(VENV)/.train
	nice -n 10 $(PY) -m baselines.train --algo ppo --scenario paper --timesteps $(PPO_STEPS) --seed 0 --out $(PPO_OUT) $(PPO_FLAGS)

# every model of docs/rl.md's tables that has been trained; without a shared run of your own, the
# shipped median seed of the recipe (baselines/pretrained/, docs/rl.md)
CMP_MODELS ?= $(if $(wildcard $(PPO_OUT)/model.zip),$(PPO_OUT),baselines/pretrained/ppo_shared_s2) \
              $(wildcard runs/ppo_residual runs/ppo_central)
compare: $(VENV)/.train
	nice -n 10 $(PY) -m baselines.compare --scenario paper --models $(CMP_MODELS) --episodes 10 --out $(CMP_OUT)

# The residual recipe (docs/rl.md, "Residual"): three seeds of baselines/configs/ppo_residual.yaml (about
# 7 min each on 2 idle cores), shipped weights-only as ppo-residual-zero-2slot's models.
train-residual-zero: $(VENV)/.train
	for s in 0 1 2; do nice -n 10 $(PY) -m baselines.train --algo ppo --residual --config baselines/configs/ppo_residual.yaml \
	    --scenario paper --timesteps 3000000 --seed $$s --out runs/ppo_residual_zero_s$$s $(PPO_FLAGS) || exit 1; \
	    $(PY) tools/ship_model.py runs/ppo_residual_zero_s$$s baselines/pretrained/ppo_residual_zero_2slot_s$$s; done

# The J-aligned residual (docs/rl.md, "Residual"): train-residual-zero's recipe with the reward set to
# the benchmark's J (baselines/configs/ppo_residual_j.yaml: formation 1, the other terms 0; about 7 min
# each on 2 cores), three seeds shipped weights-only as ppo-residual-j-2slot's models.
train-residual-j: $(VENV)/.train
	for s in 0 1 2; do nice -n 10 $(PY) -m baselines.train --algo ppo --residual --config baselines/configs/ppo_residual_j.yaml \
	    --scenario paper --timesteps 3000000 --seed $$s --out runs/ppo_residual_j_s$$s $(PPO_FLAGS) || exit 1; \
	    $(PY) tools/ship_model.py runs/ppo_residual_j_s$$s baselines/pretrained/ppo_residual_j_2slot_s$$s; done

# The recipe across training seeds (docs/rl.md "Across seeds"): five PPO-shared runs (about 6 min each
# on 2 idle cores, 20 min when shared), then their scores on paired held-out episodes.
PPO_SEEDS ?= 0 1 2 3 4
train-ppo-seeds: $(VENV)/.train
	for s in $(PPO_SEEDS); do nice -n 10 $(PY) -m baselines.train --algo ppo --scenario paper --timesteps $(PPO_STEPS) \
	    --seed $$s --out runs/ppo_shared_s$$s $(PPO_FLAGS) || exit 1; done
SEED_RUNS ?= $(or $(wildcard runs/ppo_shared_s*),$(wildcard baselines/pretrained/ppo_shared_s*))
seeds: $(VENV)/.train
	$(PY) -m baselines.seeds --runs $(SEED_RUNS) --episodes 10 --out results/seeds

# The benchmark (docs/benchmark.md): the seeded entries scored on their tasks (about 10 min on 2 idle cores),
# then the leaderboard from submissions/ (every reproducible entry re-scored; about 5 min). The learned
# entries follow the robustness protocol: trained once on nominal-v1's training settings, scored everywhere.
BENCH := $(PY) -m baselines.bench run
PPO_SHARED_RUNS   ?= $(foreach s,0 1 2 3 4,--policy baselines/pretrained/ppo_shared_s$(s))
# the --policy arguments of a learner's three seeds, folders PREFIX_s0..s2
SEEDS = $(foreach s,0 1 2,--policy $(1)_s$(s))
PPO_RESIDUAL_RUNS ?= $(call SEEDS,baselines/pretrained/ppo_residual)
PPO_SHARED_2SLOT_RUNS   ?= $(call SEEDS,baselines/pretrained/ppo_shared_2slot)
PPO_RESIDUAL_2SLOT_RUNS ?= $(call SEEDS,baselines/pretrained/ppo_residual_2slot)
PPO_RESIDUAL_ZERO_RUNS  ?= $(call SEEDS,baselines/pretrained/ppo_residual_zero_2slot)
PPO_RESIDUAL_J_RUNS     ?= $(call SEEDS,baselines/pretrained/ppo_residual_j_2slot)
# the same seeds, each acting with its per-task gate (DIR/gate.json; make track-a-gate)
PPO_RESIDUAL_J_GATED    ?= $(foreach s,0 1 2,--policy sb3:baselines/pretrained/ppo_residual_j_2slot_s$(s)+gate)
# its budget on top of the model's: the dropped J fine-tune (1 trial) besides the gate's 45 (5 shares x 9 tasks)
GATED_BUDGET := '{"tuning_trials": 46}'
GATED_DESCRIPTION := "SB3 PPO residual trained on J (ppo-residual-j-2slot's seeds), gated per task: the share of its correction in {0, 0.25, 0.5, 0.75, 1} with the best mean score on the task's last 32 training seeds, above 0 only with a paired one-sided 95 % lower bound above the base controller's (baselines.bench.gate); 0 is the controller. Tuning trials: the gate's 45 and the model's dropped J fine-tune"
BENCHMARL_MAPPO_RUNS ?= $(call SEEDS,benchmarl:baselines/pretrained/benchmarl_mappo)
BENCHMARL_IPPO_RUNS  ?= $(call SEEDS,benchmarl:baselines/pretrained/benchmarl_ippo)
submissions: $(VENV)/.train
	$(BENCH) --tasks all --policy zero --entry zero --description "zero torque (the score-0 reference)" --out submissions/zero
	$(BENCH) --tasks all --policy random:0 --entry random --description "uniform random normalized torques (seed 0)" --out submissions/random
	$(BENCH) --tasks all --policy controller:auto --entry controller-auto --description "the paper's controller (FFTESO), gains auto = tuned_20ms (Track A's score-1 reference; bare on Track B)" --out submissions/controller-auto
	$(BENCH) --tasks B --policy reference --entry classical-reference --description "each Track-B task's classical reference: the controller with the task's add-on, tuned (score 1)" --out submissions/classical-reference
	$(BENCH) --tasks A --policy controller:rl --entry controller-rl --description "the paper's controller (FFTESO), the hand-designed rl gains" --out submissions/controller-rl
	$(BENCH) --tasks A --policy controller:paper --entry controller-paper --description "the paper's controller (FFTESO), the paper's Section 4 gains (designed for 1 ms, no torque limits)" --out submissions/controller-paper
	$(BENCH) --tasks all $(PPO_SHARED_RUNS) --entry ppo-shared --description "SB3 PPO, one policy shared by the robots, curriculum, 3M robot transitions, one neighbour slot (baselines/configs/ppo.yaml)" --out submissions/ppo-shared
	$(BENCH) --tasks all $(PPO_RESIDUAL_RUNS) --entry ppo-residual --description "SB3 PPO residual on the controller (gains auto), clip(a_ctrl + 0.5 a_policy), 3M robot transitions, one neighbour slot" --out submissions/ppo-residual
	$(BENCH) --tasks all $(PPO_SHARED_2SLOT_RUNS) --entry ppo-shared-2slot --description "SB3 PPO, one shared policy, the ppo.yaml recipe on nominal-v1's training settings (two neighbour slots), 3M robot transitions" --out submissions/ppo-shared-2slot
	$(BENCH) --tasks all $(PPO_RESIDUAL_2SLOT_RUNS) --entry ppo-residual-2slot --description "SB3 PPO residual on the controller (gains auto), clip(a_ctrl + 0.5 a_policy), nominal-v1's training settings (two neighbour slots), 3M robot transitions" --out submissions/ppo-residual-2slot
	$(BENCH) --tasks A $(PPO_RESIDUAL_ZERO_RUNS) --entry ppo-residual-zero-2slot --description "SB3 PPO residual on the controller (gains auto), clip(a_ctrl + 0.1 a_policy) starting at zero (baselines/configs/ppo_residual.yaml), nominal-v1's training settings (two neighbour slots), 3M robot transitions" --out submissions/ppo-residual-zero-2slot
	$(BENCH) --tasks A --protocol per-task $(PPO_RESIDUAL_J_GATED) --entry ppo-residual-j-gated --description $(GATED_DESCRIPTION) --budget $(GATED_BUDGET) --out submissions/ppo-residual-j-gated
	$(BENCH) --tasks A $(PPO_RESIDUAL_J_RUNS) --entry ppo-residual-j-2slot --description "SB3 PPO residual on the controller (gains auto), clip(a_ctrl + 0.1 a_policy) starting at zero, trained on J: reward formation 1, slot, path-speed, along-speed and effort 0, failure 10 (baselines/configs/ppo_residual_j.yaml), nominal-v1's training settings (two neighbour slots), 3M robot transitions; the recipe kept over a 1M-transition J fine-tune of ppo-residual-zero-2slot's seed 0 on the Track-A validation seeds" --budget '{"tuning_trials": 1, "how": "ppo shared residual, baselines/configs/ppo_residual_j.yaml set by hand (ppo_residual.yaml with the reward set to J), trained on the nominal task'"'"'s training settings; one alternative measured first and dropped on the 9 Track-A tasks'"'"' validation seeds: ppo_residual_zero_2slot_s0 fine-tuned 1M robot transitions on J (lr 3e-4, no curriculum; 178 s), not counted in env_steps"}' --out submissions/ppo-residual-j-2slot
	$(BENCH) --tasks A $(BENCHMARL_MAPPO_RUNS) --entry benchmarl-mappo --description "BenchMARL 1.5.2 MAPPO (shared 64x64 tanh actor, centralised critic on state()), nominal-v1's training settings, 420k frames = 1.68M robot transitions, about 16 min a seed on 2 shared cores (exported, benchmarl:DIR)" --out submissions/benchmarl-mappo
	$(BENCH) --tasks A $(BENCHMARL_IPPO_RUNS) --entry benchmarl-ippo --description "BenchMARL 1.5.2 IPPO (shared 64x64 tanh actor, decentralised critic), nominal-v1's training settings, 420k frames = 1.68M robot transitions a seed (exported, benchmarl:DIR)" --out submissions/benchmarl-ippo
	$(BENCH) --tasks A --policy rllib:baselines/pretrained/rllib_ppo_s0 --entry rllib-ppo --description "RLlib 2.61 PPO (one shared 64x64 tanh policy, MeanStdFilter per robot), nominal-v1's training settings, 64k env steps = 256k robot transitions, one seed (exported, rllib:DIR; 4-robot teams only)" --out submissions/rllib-ppo

# Track B's learners, per task (docs/benchmark.md, "Learned entries per task"). track-b-search: each
# learner's Optuna search of the fine-tuning's learning rate and epochs on the task's validation seeds,
# as many 0.1M-transition trials as the reference's tuning transitions allow (none on bursty-links,
# whose reference has no tuning); track-b-learners: each 2-slot PPO seed warm-started on the task's
# training settings with the searched settings (0.5M robot transitions; 1M on the corridor), shipped
# actor-only in baselines/pretrained/track_b/TASK/; track-b-submissions scores them.
TRACK_B_TASKS  ?= torque-starved energy-aware bursty-links actuator-fault obstacle-corridor
TRACK_B_TRIALS := torque-starved:8 energy-aware:6 actuator-fault:16 obstacle-corridor:12
TB_SET := --set curriculum=[] --set algo_kwargs.learning_rate=3e-4 --set eval.freq=250000
# one per-task fine-tune (a warm start, the hand-set settings above) and its actor-only shipping
PER_TASK_TRAIN = nice -n 2 $(PY) -m baselines.bench train $(TB_SET)
SHIP_ACTOR     = $(PY) tools/ship_model.py --actor-only
TB_BEST = $$(test -f submissions/$$t-ppo-$$l/search.json && $(PY) -c "import json,sys; \
	print(' '.join('--set ' + s for s in json.load(open(sys.argv[1]))['best_sets']))" submissions/$$t-ppo-$$l/search.json)
TB_EXTRA = $$([ $$l = residual ] && echo --residual) $$([ $$t = energy-aware ] && echo --set env_kwargs.reward_weights.effort=1.0)
track-b-search: $(VENV)/.train
	for tn in $(TRACK_B_TRIALS); do t=$${tn%:*}; n=$${tn#*:}; for l in shared residual; do \
	    nice -n 1 $(PY) -m baselines.bench search --task $$t-v1 --init baselines/pretrained/ppo_$${l}_2slot_s0 $(TB_EXTRA) \
	        --trials $$n --trial-steps 100000 --out runs/search/$${t}_$$l || exit 1; \
	    mkdir -p submissions/$$t-ppo-$$l && cp runs/search/$${t}_$$l/search.json submissions/$$t-ppo-$$l/; \
	done; done
track-b-learners: $(VENV)/.train
	for t in $(TRACK_B_TASKS); do for l in shared residual; do for s in 0 1 2; do \
	    steps=500000; [ $$t = obstacle-corridor ] && steps=1000000; \
	    $(PER_TASK_TRAIN) --task $$t-v1 --init baselines/pretrained/ppo_$${l}_2slot_s$$s $(TB_EXTRA) \
	        --timesteps $$steps --seed $$s $(TB_BEST) --out runs/trackb/$${t}_$${l}_s$$s || exit 1; \
	    $(SHIP_ACTOR) runs/trackb/$${t}_$${l}_s$$s baselines/pretrained/track_b/$$t/ppo_$${l}_s$$s; \
	done; done; done
track-b-submissions: $(VENV)/.train
	for t in $(TRACK_B_TASKS); do for l in shared residual; do \
	    steps=500000; [ $$t = obstacle-corridor ] && steps=1000000; \
	    why=""; [ $$t = energy-aware ] && why=" (reward: effort weight 1.0, the task's J per robot)"; \
	    hp="lr 3e-4 set by hand"; srch=""; \
	    if [ -f submissions/$$t-ppo-$$l/search.json ]; then hp="learning rate and epochs from its search.json"; \
	        srch="--search submissions/$$t-ppo-$$l/search.json"; fi; \
	    $(BENCH) --tasks $$t-v1 --protocol per-task $(call SEEDS,baselines/pretrained/track_b/$$t/ppo_$${l}) $$srch \
	        --entry $$t-ppo-$$l --description "SB3 PPO $$l, ppo-$$l-2slot's seed warm-started and fine-tuned $$steps robot transitions on $$t-v1's training settings ($$hp, no curriculum)$$why" \
	        --out submissions/$$t-ppo-$$l || exit 1; \
	done; done
# Memory on bursty-links-v1 (docs/benchmark.md, "Memory"): track-b-learners' bursty-links runs with
# the last 8 feature vectors stacked (frame_stack 8; the warm start's older frames start at zero
# weight), the same budget and hand-set settings, shipped and scored as bursty-links-ppo-L-fs8.
track-b-memory: $(VENV)/.train
	for l in shared residual; do for s in 0 1 2; do \
	    $(PER_TASK_TRAIN) --task bursty-links-v1 --init baselines/pretrained/ppo_$${l}_2slot_s$$s \
	        $$([ $$l = residual ] && echo --residual) --timesteps 500000 --seed $$s --set frame_stack=8 \
	        --out runs/trackb/bursty-links_$${l}_fs8_s$$s || exit 1; \
	    $(SHIP_ACTOR) runs/trackb/bursty-links_$${l}_fs8_s$$s \
	        baselines/pretrained/track_b/bursty-links/ppo_$${l}_fs8_s$$s; \
	done; \
	$(BENCH) --tasks bursty-links-v1 --protocol per-task $(call SEEDS,baselines/pretrained/track_b/bursty-links/ppo_$${l}_fs8) \
	    --entry bursty-links-ppo-$$l-fs8 --description "SB3 PPO $$l with memory: its last 8 feature vectors stacked, ppo-$$l-2slot's seed warm-started (the older frames at zero weight) and fine-tuned 500000 robot transitions on bursty-links-v1's training settings (lr 3e-4 set by hand, no curriculum)" \
	    --out submissions/bursty-links-ppo-$$l-fs8 || exit 1; \
	done
# Track A, per task (docs/benchmark.md, "Residuals per task"): on the Track-A tasks where
# ppo-residual-2slot scores below 1, each of its seeds warm-started on the task's own training
# settings and fine-tuned as track-b-learners' bursty-links runs are (0.5M robot transitions, lr 3e-4
# and 10 epochs set by hand, no curriculum), shipped in baselines/pretrained/track_a/TASK/ and scored
# as TASK-ppo-residual.
TRACK_A_RESIDUAL_TASKS ?= figure-eight switching-graph team16 random-disturbance
track-a-residuals: $(VENV)/.train
	for t in $(TRACK_A_RESIDUAL_TASKS); do for s in 0 1 2; do \
	    $(PER_TASK_TRAIN) --task $$t-v1 --init baselines/pretrained/ppo_residual_2slot_s$$s \
	        --residual --timesteps 500000 --seed $$s --out runs/tracka/$${t}_residual_s$$s || exit 1; \
	    $(SHIP_ACTOR) runs/tracka/$${t}_residual_s$$s baselines/pretrained/track_a/$$t/ppo_residual_s$$s; \
	done; \
	$(BENCH) --tasks $$t-v1 --protocol per-task $(call SEEDS,baselines/pretrained/track_a/$$t/ppo_residual) \
	    --entry $$t-ppo-residual --description "SB3 PPO residual, ppo-residual-2slot's seed warm-started and fine-tuned 500000 robot transitions on $$t-v1's training settings (lr 3e-4 and 10 epochs set by hand, no curriculum)" \
	    --out submissions/$$t-ppo-residual || exit 1; \
	done

# The same on the three Track-A tasks where ppo-residual-j-2slot stays below 1: its seeds fine-tuned
# on the task's training settings with its own recipe and reward (J), 0.5M robot transitions, lr 3e-4
# and 10 epochs set by hand, no curriculum; scored as TASK-ppo-residual-j.
TRACK_A_RESIDUAL_J_TASKS ?= figure-eight switching-graph team16
# the task's training env_kwargs replace the config's, reward weights included: J's weights set again
J_REWARD := $(foreach k,slot path_speed along_speed effort,--set env_kwargs.reward_weights.$(k)=0) --set env_kwargs.reward_weights.formation=1
track-a-residuals-j: $(VENV)/.train
	for t in $(TRACK_A_RESIDUAL_J_TASKS); do for s in 0 1 2; do \
	    $(PER_TASK_TRAIN) --config baselines/configs/ppo_residual_j.yaml --task $$t-v1 \
	        --init baselines/pretrained/ppo_residual_j_2slot_s$$s --residual $(J_REWARD) --timesteps 500000 --seed $$s \
	        --out runs/tracka/$${t}_residual_j_s$$s || exit 1; \
	    $(SHIP_ACTOR) runs/tracka/$${t}_residual_j_s$$s baselines/pretrained/track_a/$$t/ppo_residual_j_s$$s; \
	done; \
	$(BENCH) --tasks $$t-v1 --protocol per-task $(call SEEDS,baselines/pretrained/track_a/$$t/ppo_residual_j) \
	    --entry $$t-ppo-residual-j --description "SB3 PPO residual trained on J, ppo-residual-j-2slot's seed warm-started and fine-tuned 500000 robot transitions on $$t-v1's training settings with its reward (J; lr 3e-4 and 10 epochs set by hand, no curriculum)" \
	    --out submissions/$$t-ppo-residual-j || exit 1; \
	done

# The J-trained residual gated per task (docs/benchmark.md, "A gate on the residual"): each seed's share
# of its correction chosen on every Track-A task's last 32 training seeds (baselines.bench.gate; about
# 2 min a seed), written to the model's gate.json, then scored as ppo-residual-j-gated.
track-a-gate: $(VENV)/.train
	$(PY) -m baselines.bench gate --tasks A $(PPO_RESIDUAL_J_RUNS)
	$(BENCH) --tasks A --protocol per-task $(PPO_RESIDUAL_J_GATED) --entry ppo-residual-j-gated --description $(GATED_DESCRIPTION) --budget $(GATED_BUDGET) --out submissions/ppo-residual-j-gated

# The J-aligned residual on all of Track A's training settings at once (the multi-task protocol;
# docs/benchmark.md, "Multi-task"): each ppo-residual-j-2slot seed warm-started and trained 2M robot
# transitions on nominal-v1's formations (8 x 4 robots) beside 32 robot slots of every other Track-A
# task (hand-set: lr 3e-4, 10 epochs, no curriculum; 5-8 min a seed), once with every task's reward
# as it is (--mix-scale none) and once weighted by the score's slope (score: "_scaled"); shipped
# actor-only in baselines/pretrained/track_a/multi-task/ and scored as ppo-residual-j-mix(-scaled).
TRACK_A_MIX := dropout-v1,figure-eight-v1,link-delay-v1,mismatch-noise-v1,plant-mismatch-v1,random-disturbance-v1,switching-graph-v1,team16-v1
MIX_DIR := baselines/pretrained/track_a/multi-task/ppo_residual_j
MIX_TAG = $$([ $$m = score ] && echo _scaled)
train-residual-j-mix: $(VENV)/.train
	for m in none score; do for s in 0 1 2; do \
	    $(PER_TASK_TRAIN) --task nominal-v1 --mix $(TRACK_A_MIX) --mix-scale $$m --set n_formations=8 \
	        --config baselines/configs/ppo_residual_j.yaml --init baselines/pretrained/ppo_residual_j_2slot_s$$s --residual \
	        $(J_REWARD) --timesteps 2000000 --seed $$s --out runs/tracka/multi-task$(MIX_TAG)_residual_j_s$$s || exit 1; \
	    $(SHIP_ACTOR) runs/tracka/multi-task$(MIX_TAG)_residual_j_s$$s $(MIX_DIR)$(MIX_TAG)_s$$s; done; \
	$(BENCH) --tasks A --protocol multi-task $(call SEEDS,$(MIX_DIR)$(MIX_TAG)) --entry ppo-residual-j-mix$$(echo "$(MIX_TAG)" | tr _ -) \
	    --description "SB3 PPO residual trained on J, ppo-residual-j-2slot's seed warm-started and trained 2M robot transitions on all nine Track-A tasks' training settings at once (32 robot slots each), $$([ $$m = score ] && echo 'each task'"'"'s rewards weighted by the score'"'"'s slope there' || echo 'every task'"'"'s rewards as they are') (lr 3e-4 and 10 epochs set by hand, no curriculum)" \
	    --out submissions/ppo-residual-j-mix$$(echo "$(MIX_TAG)" | tr _ -) || exit 1; done

# The multi-task residual gated per task as track-a-gate gates ppo-residual-j-2slot: the plain mixture's seeds
# (the score-weighted ones, gated the same way, scored 1.00617 against 1.00632 over the 27 chosen shares'
# training-seed means, so the plain ones were kept), entry ppo-residual-j-mix-gated (per-task protocol).
PPO_RESIDUAL_J_MIX_GATED ?= $(foreach s,0 1 2,--policy sb3:$(MIX_DIR)_s$(s)+gate)
# 3M (J) + 2M (mixture) + 7.68M (its gate) + 2M + 7.68M (the dropped score-weighted mixture and its gate)
MIX_GATED_BUDGET := '{"tuning_trials": 91, "env_steps": 22360000}'
track-a-mix-gate: $(VENV)/.train
	$(PY) -m baselines.bench gate --tasks A $(call SEEDS,$(MIX_DIR))
	$(BENCH) --tasks A --protocol per-task $(PPO_RESIDUAL_J_MIX_GATED) --entry ppo-residual-j-mix-gated --description "SB3 PPO residual trained on J and then on all nine Track-A tasks at once (ppo-residual-j-mix's seeds), gated per task as ppo-residual-j-gated is (baselines.bench.gate). Tuning trials: the gate's 45, the dropped score-weighted mixture's gate (45) and the J model's dropped fine-tune; env_steps add the dropped mixture's training and gate (2M + 7.68M robot transitions), the wall time does not" --budget $(MIX_GATED_BUDGET) --out submissions/ppo-residual-j-mix-gated

# Memory on link-delay-v1 (docs/benchmark.md, "Memory"): ppo-shared-2slot's seeds fine-tuned on the
# task's training settings as track-a-residuals' runs are (0.5M robot transitions, hand-set settings),
# with the last 4 feature vectors stacked (the links are 2 steps late) and, the control, without;
# shipped in baselines/pretrained/track_a/link-delay/ and scored as link-delay-ppo-shared(-fs4).
track-a-memory: $(VENV)/.train
	for fs in 1 4; do tag=$$([ $$fs = 1 ] || echo _fs$$fs); etag=$$(echo "$$tag" | tr _ -); for s in 0 1 2; do \
	    $(PER_TASK_TRAIN) --task link-delay-v1 --init baselines/pretrained/ppo_shared_2slot_s$$s \
	        --timesteps 500000 --seed $$s --set frame_stack=$$fs --out runs/tracka/link-delay_shared$${tag}_s$$s || exit 1; \
	    $(SHIP_ACTOR) runs/tracka/link-delay_shared$${tag}_s$$s baselines/pretrained/track_a/link-delay/ppo_shared$${tag}_s$$s; \
	done; \
	mem=""; [ $$fs = 1 ] || mem=" with memory: its last $$fs feature vectors stacked (the warm start's older frames at zero weight),"; \
	$(BENCH) --tasks link-delay-v1 --protocol per-task $(call SEEDS,baselines/pretrained/track_a/link-delay/ppo_shared$${tag}) \
	    --entry link-delay-ppo-shared$$etag --description "SB3 PPO shared$$mem ppo-shared-2slot's seed warm-started and fine-tuned 500000 robot transitions on link-delay-v1's training settings (lr 3e-4 and 10 epochs set by hand, no curriculum)" \
	    --out submissions/link-delay-ppo-shared$$etag || exit 1; \
	done

leaderboard: $(VENV)/.train
	$(PY) -m baselines.bench leaderboard --verify all

$(VENV)/.bench: $(VENV)/.train
	$(PY) -m pip install -q -e ".[bench]"
	touch $@

bench: $(VENV)/.bench
	$(PY) benchmarks/run_all.py

# Ray RLlib in its own venv: ray[rllib] pins its own gymnasium (2.61: 1.2.2). Torch CPU build first.
RLLIB_VENV := .venv-rllib
RLLIB_PY   := $(RLLIB_VENV)/bin/python
$(RLLIB_VENV)/.rllib: pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 1; }
	test -x $(RLLIB_PY) || $(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_PY) -m pip install -q --upgrade pip
	$(RLLIB_PY) -m pip install -q "torch==2.13.0"
	$(RLLIB_PY) -m pip install -q -e ".[rllib,test]"
	touch $@

rllib-deps: $(RLLIB_VENV)/.rllib

# The opt-in RLlib runs: one PPO iteration with 2 env runners, local cluster and --address.
test-rllib: $(RLLIB_VENV)/.rllib
	$(RLLIB_PY) -m pytest -q -m slow tests/rl/test_rllib.py

# TorchRL, BenchMARL and Tianshou in their own venv (torchrl pulls its own tensordict; torch CPU build first,
# then the libraries constrained to it, so no CUDA build of a newer torch comes in).
CLIENTS_VENV := .venv-clients
CLIENTS_PY   := $(CLIENTS_VENV)/bin/python
$(CLIENTS_VENV)/.clients: pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 1; }
	test -x $(CLIENTS_PY) || $(PYTHON) -m venv $(CLIENTS_VENV)
	$(CLIENTS_PY) -m pip install -q --upgrade pip
	$(CLIENTS_PY) -m pip install -q "torch==2.13.0"
	$(CLIENTS_PY) -m pip install -q -e ".[clients,test]"
	touch $@

clients-deps: $(CLIENTS_VENV)/.clients

# The opt-in client runs (about 2 min on 2 cores; docs/clients.md).
test-clients: $(CLIENTS_VENV)/.clients
	$(CLIENTS_PY) -m pytest -q -m clients tests/clients/test_clients.py

clean:
	rm -rf $(VENV) results runs
