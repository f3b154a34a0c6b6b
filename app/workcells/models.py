"""A stored workcell: the floor, zones, locations, robot and items (and
optional cost, simulation, diversity and sensitivity settings) that goal
assignments are posted against."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import String
from sqlalchemy.orm import Mapped, mapped_column

from ..db import Base, UTCDateTime, utcnow


class Workcell(Base):
    __tablename__ = "workcells"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    document: Mapped[dict] = mapped_column()  # the scenario parts, validated
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    created_by: Mapped[str] = mapped_column(String(120))
