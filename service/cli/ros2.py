"""`grasp ros2`: the service answering ROS 2 camera topics with grasp topics over DDS (and HTTP as usual)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("ros2", help="answer ROS 2 camera topics with grasp topics over DDS (and serve HTTP too)")
    p.add_argument("--color", default="/camera/color/image_raw", help="colour topic (rgb8 or bgr8)")
    p.add_argument(
        "--depth", default="/camera/aligned_depth_to_color/image_raw", help="aligned depth (16UC1 mm or 32FC1 m)"
    )
    p.add_argument("--camera-info", default="/camera/color/camera_info", help="the colour camera's intrinsics")
    p.add_argument("--grasps", default="/grasps", help="geometry_msgs/PoseArray out (camera frame, metres)")
    p.add_argument("--detections", default="/grasp_detections", help="vision_msgs/Detection2DArray out")
    p.add_argument("--top-k", type=int, default=5, help="grasps per frame (spread over objects first)")
    p.add_argument("--min-quality", type=float, default=0.0)
    p.add_argument("--domain-id", type=int, help="DDS domain (default: ROS_DOMAIN_ID, else 0)")
    p.add_argument("--host")
    p.add_argument("--port", type=int)
    p.add_argument("--model", type=Path)
    return p


def run(args: argparse.Namespace) -> int:
    try:
        from service.ros2.bridge import AnswerOptions, Topics, ros2_bridge
    except ImportError as exc:
        print(f"grasp ros2: needs the ros2 extra (pip install '.[ros2]'): {exc}", file=sys.stderr)
        return 2
    from service.server import serve

    topics = Topics(args.color, args.depth, args.camera_info, args.grasps, args.detections)
    bridge = ros2_bridge(topics, AnswerOptions(args.top_k, args.min_quality), args.domain_id)
    return serve(host=args.host, port=args.port, model=args.model, attachments=[bridge])
