// A ROS 2 camera driver and grasp consumer as Fast DDS (rmw_fastrtps's vendor) puts them on the
// wire: a second DDS implementation for `grasp ros2`'s tests (tests/ros2/test_fastdds.py).
//
//   fastdds_peer DOMAIN FRAME_DIR COUNT COLOUR_TOPIC DEPTH_TOPIC INFO_TOPIC GRASPS_TOPIC
//
// The topics are DDS names (rt/...); the test passes `grasp ros2`'s defaults (service/ros2/topics.py).
// FRAME_DIR holds frame.txt ("width height fx fy cx cy"), rgb.raw (rgb8 rows) and depth.raw
// (16UC1 millimetres, little-endian rows). The peer waits until the bridge's readers and writer
// match its own, then publishes the frame COUNT times (stamps 1..COUNT, one at a time), each with
// its camera info first as a camera driver does (one info sent once before discovery has settled on
// the reader's side can be lost to a volatile reader), and prints each answer read back from /grasps:
//
//   answer STAMP N            then N lines of   pose X Y Z QX QY QZ QW
//
// It exits 0 when every frame was answered, 1 on a frame left unanswered for 30 s, 2 on bad
// arguments or no match within 60 s. The grasps reader keeps the last 10 samples (Fast DDS's
// default history is keep-last 1) and is read until each answer comes, not until input ends.

#include <chrono>
#include <cstdint>
#include <fstream>
#include <iostream>
#include <iterator>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/Topic.hpp>

#include "generated/ros_cameraPubSubTypes.h"

using namespace eprosima::fastdds::dds;
namespace ros_sensor = sensor_msgs::msg::dds_;
namespace ros_geometry = geometry_msgs::msg::dds_;

namespace {

const char *FRAME_ID = "camera_color_optical_frame";

struct Frame {
    uint32_t width = 0, height = 0;
    double fx = 0, fy = 0, cx = 0, cy = 0;
    std::vector<uint8_t> rgb, depth;
};

std::vector<uint8_t> read_bytes(const std::string &path) {
    std::ifstream in(path, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

bool read_frame(const std::string &dir, Frame &f) {
    std::ifstream meta(dir + "/frame.txt");
    if (!(meta >> f.width >> f.height >> f.fx >> f.fy >> f.cx >> f.cy)) {
        std::cerr << "fastdds_peer: cannot read " << dir << "/frame.txt\n";
        return false;
    }
    f.rgb = read_bytes(dir + "/rgb.raw");
    f.depth = read_bytes(dir + "/depth.raw");
    if (f.rgb.size() != size_t(f.width) * f.height * 3 || f.depth.size() != size_t(f.width) * f.height * 2) {
        std::cerr << "fastdds_peer: rgb.raw or depth.raw is not " << f.width << "x" << f.height << "\n";
        return false;
    }
    return true;
}

ros_sensor::Image_ image(const Frame &f, int32_t stamp, const char *encoding, const std::vector<uint8_t> &data,
                         uint32_t bytes_per_pixel) {
    ros_sensor::Image_ msg;
    msg.header().stamp().sec(stamp);
    msg.header().stamp().nanosec(500);
    msg.header().frame_id(FRAME_ID);
    msg.height(f.height);
    msg.width(f.width);
    msg.encoding(encoding);
    msg.is_bigendian(0);
    msg.step(f.width * bytes_per_pixel);
    msg.data(data);
    return msg;
}

ros_sensor::CameraInfo_ camera_info(const Frame &f, int32_t stamp) {
    ros_sensor::CameraInfo_ msg;
    msg.header().stamp().sec(stamp);
    msg.header().frame_id(FRAME_ID);
    msg.height(f.height);
    msg.width(f.width);
    msg.distortion_model("plumb_bob");
    msg.k({f.fx, 0, f.cx, 0, f.fy, f.cy, 0, 0, 1});
    msg.r({1, 0, 0, 0, 1, 0, 0, 0, 1});
    msg.p({f.fx, 0, f.cx, 0, 0, f.fy, f.cy, 0, 0, 0, 1, 0});
    return msg;
}

template <typename Ready> bool wait_until(Ready ready, std::chrono::seconds limit) {
    const auto deadline = std::chrono::steady_clock::now() + limit;
    while (!ready()) {
        if (std::chrono::steady_clock::now() > deadline) return false;
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return true;
}

// The PoseArray answering `stamp`, printed; false when none comes within 30 s.
bool read_answer(DataReader *reader, int32_t stamp) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < deadline) {
        reader->wait_for_unread_message(eprosima::fastrtps::Duration_t(1, 0));
        ros_geometry::PoseArray_ msg;
        SampleInfo info;
        while (reader->take_next_sample(&msg, &info) == ReturnCode_t::RETCODE_OK) {
            if (!info.valid_data || msg.header().stamp().sec() != stamp) continue;
            std::cout << "answer " << stamp << " " << msg.poses().size() << "\n";
            for (const auto &p : msg.poses()) {
                std::cout.precision(17);
                std::cout << "pose " << p.position().x() << " " << p.position().y() << " " << p.position().z() << " "
                          << p.orientation().x() << " " << p.orientation().y() << " " << p.orientation().z() << " "
                          << p.orientation().w() << "\n";
            }
            std::cout.flush();
            return true;
        }
    }
    return false;
}

}  // namespace

int main(int argc, char **argv) {
    if (argc != 8) {
        std::cerr << "usage: fastdds_peer DOMAIN FRAME_DIR COUNT COLOUR_TOPIC DEPTH_TOPIC INFO_TOPIC GRASPS_TOPIC\n";
        return 2;
    }
    const int domain = std::stoi(argv[1]);
    const int count = std::stoi(argv[3]);
    Frame frame;
    if (!read_frame(argv[2], frame)) return 2;

    auto *factory = DomainParticipantFactory::get_instance();
    DomainParticipant *participant = factory->create_participant(domain, PARTICIPANT_QOS_DEFAULT);
    if (participant == nullptr) {
        std::cerr << "fastdds_peer: cannot create a participant on domain " << domain << "\n";
        return 2;
    }
    TypeSupport image_type(new ros_sensor::Image_PubSubType());
    TypeSupport info_type(new ros_sensor::CameraInfo_PubSubType());
    TypeSupport poses_type(new ros_geometry::PoseArray_PubSubType());
    image_type.register_type(participant);
    info_type.register_type(participant);
    poses_type.register_type(participant);

    Publisher *publisher = participant->create_publisher(PUBLISHER_QOS_DEFAULT);
    Subscriber *subscriber = participant->create_subscriber(SUBSCRIBER_QOS_DEFAULT);
    auto topic = [&](const char *name, TypeSupport &type) {
        return participant->create_topic(name, type.get_type_name(), TOPIC_QOS_DEFAULT);
    };
    DataWriter *colour = publisher->create_datawriter(topic(argv[4], image_type), DATAWRITER_QOS_DEFAULT);
    DataWriter *depth = publisher->create_datawriter(topic(argv[5], image_type), DATAWRITER_QOS_DEFAULT);
    DataWriter *info = publisher->create_datawriter(topic(argv[6], info_type), DATAWRITER_QOS_DEFAULT);
    DataReaderQos reader_qos = DATAREADER_QOS_DEFAULT;
    reader_qos.reliability().kind = RELIABLE_RELIABILITY_QOS;
    reader_qos.history().kind = KEEP_LAST_HISTORY_QOS;
    reader_qos.history().depth = 10;
    DataReader *grasps = subscriber->create_datareader(topic(argv[7], poses_type), reader_qos);

    auto matched = [&] {
        PublicationMatchedStatus pub;
        SubscriptionMatchedStatus sub;
        for (DataWriter *w : {colour, depth, info}) {
            w->get_publication_matched_status(pub);
            if (pub.current_count == 0) return false;
        }
        grasps->get_subscription_matched_status(sub);
        return sub.current_count > 0;
    };
    if (!wait_until(matched, std::chrono::seconds(60))) {
        std::cerr << "fastdds_peer: the bridge's endpoints did not match within 60 s\n";
        return 2;
    }
    for (int32_t stamp = 1; stamp <= count; ++stamp) {
        auto info_msg = camera_info(frame, stamp);
        info->write(&info_msg);
        std::this_thread::sleep_for(std::chrono::milliseconds(100));  // the info read before its frame
        auto colour_msg = image(frame, stamp, "rgb8", frame.rgb, 3);
        auto depth_msg = image(frame, stamp, "16UC1", frame.depth, 2);
        colour->write(&colour_msg);
        depth->write(&depth_msg);
        if (!read_answer(grasps, stamp)) {
            std::cerr << "fastdds_peer: no answer for stamp " << stamp << "\n";
            return 1;
        }
    }
    participant->delete_contained_entities();
    factory->delete_participant(participant);
    return 0;
}
