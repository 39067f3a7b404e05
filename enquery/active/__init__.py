"""Active queries: ask the next query where a reward ensemble is least sure, round by round."""

from enquery.active.rounds import ActiveConfig, RoundState, run_rounds
from enquery.active.selection import SELECTIONS, acquisition, enq_candidates, top_k

__all__ = ["SELECTIONS", "ActiveConfig", "RoundState", "acquisition", "enq_candidates",
           "run_rounds", "top_k"]
