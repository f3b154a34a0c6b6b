"""app.db.on_commit: the hook the job and webhook queues hand work over with
after a commit.  A rollback first removes it (it raised TypeError before:
SQLAlchemy's after_soft_rollback passes two arguments), so a request whose
transaction failed never enqueues, and its rollback never fails on the hook."""

from sqlalchemy import text

from app.db import make_engine, make_sessionmaker, on_commit


def test_runs_once_on_commit_and_never_after_a_rollback(tmp_path):
    factory = make_sessionmaker(make_engine(f"sqlite:///{tmp_path}/x.db"))
    ran = []
    with factory() as db:
        db.execute(text("SELECT 1"))
        on_commit(db, lambda: ran.append("rolled back"))
        db.rollback()
        db.execute(text("SELECT 1"))
        db.commit()
    with factory() as db:
        db.execute(text("SELECT 1"))
        on_commit(db, lambda: ran.append("committed"))
        db.commit()
        db.execute(text("SELECT 1"))
        db.commit()
    assert ran == ["committed"]
