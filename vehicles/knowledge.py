"""The newest state report a vehicle has received from each other vehicle."""
from __future__ import annotations

import math
from typing import Iterable

from vehicles.messages import AppMessage, Received


class NewestReports:
    """Delivered state reports, the newest per source by generation timestamp.

    Older or repeated reports, the vehicle's own and application messages are not news.
    """

    def __init__(self, own_id: str) -> None:
        self.own_id = own_id
        self.by_source: dict[str, Received] = {}
        self._oldest_s = math.inf  # a lower bound of the generation times known

    def offer(self, delivery: Received) -> bool:
        """Keep ``delivery`` if it is news: a state report newer than what is known of its source."""
        report = delivery.message
        if isinstance(report, AppMessage) or report.source == self.own_id:
            return False
        known = self.by_source.get(report.source)
        if known is not None and report.t_gen_s <= known.message.t_gen_s:
            return False
        self.by_source[report.source] = delivery
        self._oldest_s = min(self._oldest_s, report.t_gen_s)
        return True

    def replace(self, deliveries: Iterable[Received]) -> None:
        """Replace everything known by ``deliveries`` (the own reports among them are ignored)."""
        self.by_source = {d.message.source: d for d in deliveries if d.message.source != self.own_id}
        self._reset_oldest()

    def forget_stale(self, t_s: float, staleness_s: float) -> None:
        """Drop the reports generated more than ``staleness_s`` before ``t_s``."""
        if t_s - self._oldest_s > staleness_s:  # something may be stale
            self.by_source = {s: d for s, d in self.by_source.items()
                              if t_s - d.message.t_gen_s <= staleness_s}
            self._reset_oldest()

    def _reset_oldest(self) -> None:
        self._oldest_s = min((d.message.t_gen_s for d in self.by_source.values()), default=math.inf)
