"""Rollouts of experts and policies, videos, results files."""
