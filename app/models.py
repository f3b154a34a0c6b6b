"""Every table, imported in one place (Alembic's metadata, create_all in tests)."""

from .auth.models import Audit, Token, User  # noqa: F401
from .db import Base  # noqa: F401
from .jobs.models import Job  # noqa: F401
from .sessions.models import (  # noqa: F401
    Approval,
    ApprovalSeq,
    PlanningSession,
    PlanRow,
    ReviewDoc,
    Revision,
    SensitivityRowDB,
)
from .workcells.models import Workcell  # noqa: F401
from .webhooks.models import Webhook, WebhookDelivery  # noqa: F401
