"""Detection power of ``bayes-sideswipe check`` against the size of a hidden effect.

This is ``bayes-sideswipe sweep`` (:mod:`bayes_sideswipe.sweep`), kept here
under its old name; every option of the command works, ``--workers N`` too.
For each effect and size, over several seeds: a synthetic database of 40 fully
instrumented barrier tests with the effect hidden in its truth; the check with
all candidates. Prints, per (effect, size): how often the base model is
flagged, the effect ranks first, its confirming fit is kept (ELPD-LOO > 2 SE),
the conclusion names it, the 90 % interval of its fitted size covers the
truth; and the mean RMSE before -> after; "any kept" is how often any candidate
was kept. Size 0 / effect ``none`` is the control.

    python bench/hidden_effect_sweep.py                     # all effects, 3 sizes, 5 seeds (~20 min)
    python bench/hidden_effect_sweep.py --effects tire_impulse --sizes 1.0 --seeds 10 --workers 2
    # the out-of-model robustness suite (issue 11): 20 controls, 10 per effect at the moderate size
    python bench/hidden_effect_sweep.py --nuisance off --effects none --sizes 1 --seeds 20 \
        --user examples/effects/video_scale.py
    python bench/hidden_effect_sweep.py --nuisance off --sizes 1 --seeds 10 \
        --effects tire_impulse,contact_moment,marker_offset,video_scale --user examples/effects/video_scale.py
    # the same under issue 11's instrumentation (video, measured phi, 3 % load cells on 80 % of the tests)
    python bench/hidden_effect_sweep.py --nuisance off --level mixed ...   # the two commands above, --level added
    # ... and with e's population learned (docs/sweeps/off_model_mixed_learned_e.csv)
    python bench/hidden_effect_sweep.py --nuisance off --level mixed --e-prior learned --sizes 1 --seeds 10 \
        --effects marker_offset,contact_moment,video_scale,tire_impulse --user examples/effects/video_scale.py --workers 2
    # vehicle-to-vehicle tests: 20 barrier and 10 head-on vehicle-to-vehicle tests per database
    python bench/hidden_effect_sweep.py --nuisance off --n-tests 20 --pairs 10 --sizes 1 --seeds 3 \
        --effects none,tire_impulse,contact_moment,marker_offset --user examples/effects/video_scale.py
"""

import sys

from bayes_sideswipe.cli import main

if __name__ == "__main__":
    sys.exit(main(["sweep", *sys.argv[1:]]))
