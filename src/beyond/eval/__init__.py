"""Evaluation: the resumable, parallel episode runner, summaries with confidence intervals, videos."""

from beyond.eval.results import leaderboard, render_table, results_json, summarize
from beyond.eval.runner import EvalResult, evaluate, read_results

__all__ = ["EvalResult", "evaluate", "leaderboard", "read_results", "render_table", "results_json", "summarize"]
