"""Stages that read and write run directories (the online pipeline's steps, without Prefect)."""
