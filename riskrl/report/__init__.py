"""Run directories -> the paper's figures and summary tables (issue 4).

``riskrl.report.build.build_report(run_dir)`` draws everything; ``figures`` holds the plot
functions (optional Axes in, Axes out), ``data`` the computations they show, ``tables`` the
summary table. Nothing is imported here, so ``import riskrl.report.x`` stays cheap.
"""
