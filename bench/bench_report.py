"""Where ``report.write_outputs`` spends its time on the pickup case (issue 12: the report was 7 of the 12 s).

Reconstructs ``cases/pickup_crossover.yaml`` once, then times ``write_outputs`` end to end (twice: the
first call also imports matplotlib and typst) and each of its steps alone: the posterior netCDF, every
figure (drawing and PNG), the report data and the typst PDF. Run: ``.venv/bin/python bench/bench_report.py``
(``--profile`` adds cProfile's top 25 by cumulative time of one ``write_outputs``).

Session 20, nothing else running: 2.9-3.2 s a call (0.2 netCDF, 0.4-0.9 per figure, typst 0.02); the figures'
constrained layout is 1.1 s of their 2.5 s (``layout=None`` would need hand-set margins for the outside legends).
"""

import argparse
import cProfile
import pstats
import tempfile
import time
from pathlib import Path

CASE = "cases/pickup_crossover.yaml"


def timed(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--profile", action="store_true")
    a = p.parse_args()
    from bayes_sideswipe import report
    from bayes_sideswipe.case import load_case
    from bayes_sideswipe.reconstruct import reconstruct

    rec = reconstruct(load_case(CASE), progress=False)
    with tempfile.TemporaryDirectory() as out:
        for label in ("first call", "second call"):
            t, _ = timed(lambda: report.write_outputs(rec, out, resolved_case={}, command="bench"))
            print(f"write_outputs, {label:<11}: {t:5.2f} s")
        folder = Path(out)
        prov = report.provenance(rec, "bench")
        t, _ = timed(lambda: report._write_posterior(rec.datatree, folder / "p.nc", prov))
        print(f"  posterior netCDF : {t:5.2f} s")
        for name, make in report.figure_makers(rec).items():
            t_draw, fig = timed(make)
            t_png, _ = timed(lambda: fig.savefig(folder / f"{name}.png", **report.PNG_OPTIONS))
            print(f"  figure {name:<21}: draw {t_draw:5.2f} s, PNG {t_png:5.2f} s")
        figures = {f: f"{f}.png" for f in report._figures(rec)}
        t, _ = timed(lambda: report.report_data(rec, resolved_case={}, prov=prov, reference={},
                                                reference_label="reference", figures=figures))
        print(f"  report data      : {t:5.2f} s")
        t, _ = timed(lambda: report._compile_pdf(folder / "report.typ", folder / "again.pdf"))  # written above
        print(f"  typst PDF        : {t:5.2f} s")
        if a.profile:
            prof = cProfile.Profile()
            prof.runcall(report.write_outputs, rec, out, resolved_case={}, command="bench")
            pstats.Stats(prof).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    main()
