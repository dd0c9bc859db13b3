"""``empc report``: render docs/results.md from a sweep's exported CSVs.

    # export runs.csv, evaluation_episodes.csv (and run_configs.json) of the sweep(s) into
    # docs/results/, then render
    empc report --api http://127.0.0.1:8000 --sweep 1 [--sweep 2] [--output docs/results.md]
    # render from files already exported
    empc report --csv-dir docs/results

Nothing in the output is typed by hand but the paper's Table I (``worker.config.paper.TABLE_ONE``): the
tables, the calibration of the baselines, the paired comparisons, the claims, the timings and the
figure are computed from the exported files. Baseline settings are chosen on validation starts
only (``validation_cost``), never on the x0 or test cost; test starts are only scored.

Several sweeps are read together (the robust grid's safe arm is compared with the Table I
grid's learners, its paper arm); a run name planned by two grids (the baselines both grids
plan) is counted once, and a rerun sweep's runs of the same names are replicates that the cells
pool (``aggregation.deduplicate``). With safe-arm runs present the report adds
the robust grid's section: every learner x arm beside the calibrated baselines, the best learned
configuration per rho_c chosen on validation starts, a verdict on each goal line, and that
configuration's RunConfig as ``docs/results/best_trigger_rho_<rho_c>.json``.

One job per module, in the order the data flows:

- ``methods``: the grids' methods (labels, arms, settings) and shared constants;
- ``loading``: export through the server's API, read the exported files;
- ``stats``: pure statistics (spreads, the paired bootstrap), tested on their own;
- ``aggregation``: runs to cells (deduplication, calibration, comparisons, learner cells);
- ``formatting``: how numbers and intervals are written;
- ``sections``, ``robust_section``, ``summary``, ``timing``: the Markdown sections;
- ``verdicts``: the goal lines;
- ``figures``: the trade-off figure;
- ``command``: ``render`` and the ``empc report`` arguments.
"""

from worker.report.command import add_arguments, main, render

__all__ = ["add_arguments", "main", "render"]
