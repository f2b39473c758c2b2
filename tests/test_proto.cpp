// The gRPC API (proto/wetbed/v1/wetbed.proto): messages round-trip through
// the wire format, optional fields keep "not given" apart from a value, the
// service stubs and bases are generated, and the Scene message matches the
// solver's scene schema key for key (names, types, enum texts).
#include <gtest/gtest.h>

#include <cctype>
#include <memory>
#include <set>
#include <string>
#include <type_traits>

#include "wetbed/scene/scene.hpp"
#include "wetbed/v1/wetbed.grpc.pb.h"

namespace v1 = wetbed::v1;
namespace pb = google::protobuf;

namespace {

// The scene text of an enum value: drop the enum's prefix, lower-case,
// '_' -> '-' (the rule stated at the top of wetbed.proto).
std::string scene_text(const pb::EnumValueDescriptor& value) {
  std::string prefix;
  for (char c : value.type()->name()) {
    if (std::isupper(static_cast<unsigned char>(c)) && !prefix.empty()) prefix += '_';
    prefix += static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  }
  prefix += '_';
  std::string name = value.name();
  EXPECT_EQ(name.rfind(prefix, 0), 0u) << name << " lacks the prefix " << prefix;
  std::string out;
  for (char c : name.substr(prefix.size()))
    out += c == '_' ? '-' : static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

}  // namespace

TEST(Proto, SubmitSweepRequestRoundTrips) {
  v1::SubmitSweepRequest req;
  req.set_request_id("3f1c2a9e-7d4b-4c61-9a8e-2b5f0c6d1e7a");
  v1::SweepSpec* spec = req.mutable_spec();
  spec->set_name("bond-scan");
  spec->set_max_attempts(3);
  spec->set_mode(v1::SweepSpec::CARTESIAN);
  v1::Scene* base = spec->mutable_base();
  base->set_preset(v1::PRESET_FLUIDIZED);
  base->set_phi(0.05);
  base->set_lambda(0.0015);
  base->set_nx(6);
  base->set_drag_law(v1::DRAG_LAW_WEN_YU);
  base->set_filter_cells("");  // given, and empty: no filtering
  v1::SweepAxis* bo = spec->add_axes();
  bo->set_key("Bo");
  for (double v : {0.0, 5.0, 10.0, 25.0}) bo->add_values()->set_double_value(v);
  v1::SweepAxis* lam = spec->add_axes();
  lam->set_key("Lambda");
  lam->mutable_spacing()->set_kind(v1::Spacing::LOG10);
  lam->mutable_spacing()->set_start(-3);
  lam->mutable_spacing()->set_stop(-2);
  lam->mutable_spacing()->set_count(3);

  std::string wire;
  ASSERT_TRUE(req.SerializeToString(&wire));
  v1::SubmitSweepRequest back;
  ASSERT_TRUE(back.ParseFromString(wire));

  EXPECT_EQ(back.request_id(), req.request_id());
  ASSERT_EQ(back.source_case(), v1::SubmitSweepRequest::kSpec);
  const v1::SweepSpec& s = back.spec();
  EXPECT_EQ(s.name(), "bond-scan");
  ASSERT_TRUE(s.has_max_attempts());
  EXPECT_EQ(s.max_attempts(), 3);
  EXPECT_FALSE(s.has_priority());    // not given: the default 0
  EXPECT_FALSE(s.has_replicates());  // not given: the default 1
  EXPECT_EQ(s.mode(), v1::SweepSpec::CARTESIAN);
  const v1::Scene& sc = s.base();
  EXPECT_EQ(sc.preset(), v1::PRESET_FLUIDIZED);
  ASSERT_TRUE(sc.has_phi());
  EXPECT_DOUBLE_EQ(sc.phi(), 0.05);
  EXPECT_DOUBLE_EQ(sc.lambda(), 0.0015);
  EXPECT_EQ(sc.nx(), 6);
  EXPECT_EQ(sc.drag_law(), v1::DRAG_LAW_WEN_YU);
  // Optional fields left unset read as not present (the documented default),
  // even where the default differs from proto3's zero. (C++ accessors are
  // lower-case, has_bo(); the field names keep the scene keys' spelling.)
  EXPECT_FALSE(sc.has_bo());
  EXPECT_FALSE(sc.has_dt_p());
  EXPECT_FALSE(sc.has_ny());
  EXPECT_FALSE(sc.has_bridges());
  EXPECT_FALSE(sc.has_spin_a());
  EXPECT_EQ(sc.coupling(), v1::COUPLING_UNSPECIFIED);
  // An empty string that was given stays given.
  EXPECT_TRUE(sc.has_filter_cells());
  EXPECT_EQ(sc.filter_cells(), "");
  ASSERT_EQ(s.axes_size(), 2);
  EXPECT_EQ(s.axes(0).key(), "Bo");
  ASSERT_EQ(s.axes(0).values_size(), 4);
  EXPECT_EQ(s.axes(0).values(3).kind_case(), v1::SweepValue::kDoubleValue);
  EXPECT_DOUBLE_EQ(s.axes(0).values(3).double_value(), 25.0);
  EXPECT_FALSE(s.axes(0).has_spacing());
  ASSERT_TRUE(s.axes(1).has_spacing());
  EXPECT_EQ(s.axes(1).spacing().kind(), v1::Spacing::LOG10);
  EXPECT_EQ(s.axes(1).spacing().count(), 3);

  // The other source: the sweep file's text, for the server to parse.
  v1::SubmitSweepRequest file;
  file.set_request_id("r2");
  file.set_sweep_toml("name = \"bond-scan\"\n[scene]\npreset = \"fluidized\"\n");
  file.set_source_name("bond-scan.toml");
  ASSERT_TRUE(back.ParseFromString(file.SerializeAsString()));
  EXPECT_EQ(back.source_case(), v1::SubmitSweepRequest::kSweepToml);
  EXPECT_FALSE(back.has_spec());
  EXPECT_EQ(back.sweep_toml(), file.sweep_toml());
  EXPECT_EQ(back.source_name(), "bond-scan.toml");
}

TEST(Proto, JobRoundTrips) {
  v1::Job job;
  job.set_name("sweeps/abc/jobs/7");
  job.set_index(7);
  (*job.mutable_point())["Bo"].set_double_value(10.0);
  (*job.mutable_point())["drag_law"].set_string_value("wen-yu");
  (*job.mutable_point())["seed"].set_int64_value(4242);
  job.set_replicate(1);
  job.set_seed(4242);
  job.set_scene_toml("Bo = 10.0\npreset = \"fluidized\"\n");
  job.set_scene_hash(std::string(64, 'a'));
  job.set_state(v1::Job::RUNNING);
  job.set_attempt_count(2);
  job.set_max_attempts(3);
  v1::Progress* p = job.mutable_progress();
  p->set_simulated_time_s(0.125);
  p->set_t_end_s(0.5);
  p->set_fraction(0.25);
  p->set_wall_seconds(61.5);
  p->mutable_update_time()->set_seconds(1'700'000'000);
  v1::Attempt* a = job.add_attempts();
  a->set_number(1);
  a->set_worker_id("node1:1234:ab12");
  a->set_host("node1");
  a->set_slurm_job_id("98765");
  a->set_outcome(v1::ATTEMPT_OUTCOME_LEASE_EXPIRED);
  a->set_end_simulated_time_s(0.1);
  a->set_resumed_from_checkpoint(false);
  v1::Attempt* a2 = job.add_attempts();
  a2->set_number(2);
  a2->set_resumed_from_checkpoint(true);
  a2->set_start_simulated_time_s(0.1);
  v1::ResultSummary* r = job.mutable_result();
  (*r->mutable_numbers())["slip_over_vt_mean"] = 0.83;
  (*r->mutable_texts())["scene_hash"] = job.scene_hash();
  (*r->mutable_units())["v_t"] = "m/s";
  r->set_file_size_bytes(123456);
  r->set_file_sha256(std::string(64, '0'));

  v1::Job back;
  ASSERT_TRUE(back.ParseFromString(job.SerializeAsString()));
  EXPECT_EQ(back.name(), "sweeps/abc/jobs/7");
  EXPECT_EQ(back.index(), 7);
  ASSERT_EQ(back.point_size(), 3);
  EXPECT_DOUBLE_EQ(back.point().at("Bo").double_value(), 10.0);
  EXPECT_EQ(back.point().at("drag_law").string_value(), "wen-yu");
  EXPECT_EQ(back.point().at("seed").kind_case(), v1::SweepValue::kInt64Value);
  EXPECT_EQ(back.state(), v1::Job::RUNNING);
  EXPECT_EQ(back.attempt_count(), 2);
  EXPECT_DOUBLE_EQ(back.progress().fraction(), 0.25);
  EXPECT_EQ(back.progress().update_time().seconds(), 1'700'000'000);
  // No slip estimate reported yet: not present, rather than a zero slip.
  EXPECT_FALSE(back.progress().has_slip_over_vt());
  EXPECT_FALSE(back.progress().has_slip_over_vt_sem());
  EXPECT_FALSE(back.has_checkpoint_simulated_time_s());
  ASSERT_EQ(back.attempts_size(), 2);
  EXPECT_EQ(back.attempts(0).outcome(), v1::ATTEMPT_OUTCOME_LEASE_EXPIRED);
  EXPECT_TRUE(back.attempts(0).has_slurm_job_id());
  EXPECT_EQ(back.attempts(0).slurm_job_id(), "98765");
  EXPECT_FALSE(back.attempts(0).has_slurm_array_task_id());
  EXPECT_FALSE(back.attempts(0).has_end_time());
  EXPECT_TRUE(back.attempts(1).resumed_from_checkpoint());
  EXPECT_DOUBLE_EQ(back.result().numbers().at("slip_over_vt_mean"), 0.83);
  EXPECT_EQ(back.result().texts().at("scene_hash"), job.scene_hash());
  EXPECT_EQ(back.result().file_size_bytes(), 123456);

  // A lease response without a job ("none came up") is distinguishable.
  v1::LeaseJobResponse empty;
  v1::LeaseJobResponse parsed;
  ASSERT_TRUE(parsed.ParseFromString(empty.SerializeAsString()));
  EXPECT_FALSE(parsed.has_lease());
  EXPECT_FALSE(parsed.has_job());
}

TEST(Proto, ServiceStubsAndBasesAreGenerated) {
  // Client stubs: NewStub is declared with the usual signature.
  using SweepNewStub = std::unique_ptr<v1::SweepService::Stub> (*)(const std::shared_ptr<grpc::ChannelInterface>&,
                                                                  const grpc::StubOptions&);
  using WorkerNewStub = std::unique_ptr<v1::WorkerService::Stub> (*)(
      const std::shared_ptr<grpc::ChannelInterface>&, const grpc::StubOptions&);
  SweepNewStub sweep_new = &v1::SweepService::NewStub;
  WorkerNewStub worker_new = &v1::WorkerService::NewStub;
  EXPECT_NE(sweep_new, nullptr);
  EXPECT_NE(worker_new, nullptr);
  static_assert(std::is_base_of_v<v1::SweepService::StubInterface, v1::SweepService::Stub>);
  static_assert(std::is_base_of_v<v1::WorkerService::StubInterface, v1::WorkerService::Stub>);
  // Streaming shapes: DownloadResult server-streams, UploadResult client-streams.
  static_assert(std::is_same_v<decltype(std::declval<v1::SweepService::Stub&>().DownloadResult(
                                   nullptr, std::declval<const v1::DownloadResultRequest&>())),
                               std::unique_ptr<grpc::ClientReader<v1::DownloadResultResponse>>>);
  static_assert(std::is_same_v<decltype(std::declval<v1::WorkerService::Stub&>().UploadResult(
                                   nullptr, std::declval<v1::UploadResultResponse*>())),
                               std::unique_ptr<grpc::ClientWriter<v1::UploadResultRequest>>>);

  // Server bases: an unimplemented method answers UNIMPLEMENTED (no network).
  v1::SweepService::Service sweep_service;
  v1::GetSweepRequest get;
  get.set_name("sweeps/x");
  v1::Sweep sweep;
  EXPECT_EQ(sweep_service.GetSweep(nullptr, &get, &sweep).error_code(), grpc::StatusCode::UNIMPLEMENTED);
  v1::WorkerService::Service worker_service;
  v1::LeaseJobRequest lease;
  lease.set_wait_seconds(0);
  v1::LeaseJobResponse leased;
  EXPECT_EQ(worker_service.LeaseJob(nullptr, &lease, &leased).error_code(), grpc::StatusCode::UNIMPLEMENTED);

  // Method names as generic gRPC tools see them.
  const pb::FileDescriptor* file = v1::Scene::descriptor()->file();
  const pb::ServiceDescriptor* sd = file->FindServiceByName("SweepService");
  ASSERT_NE(sd, nullptr);
  EXPECT_EQ(sd->full_name(), "wetbed.v1.SweepService");
  for (const char* m : {"SubmitSweep", "GetSweep", "ListSweeps", "ListJobs", "GetJob", "CancelSweep", "CancelJob",
                        "RetryJob", "DownloadResult"})
    EXPECT_NE(sd->FindMethodByName(m), nullptr) << m;
  const pb::ServiceDescriptor* wd = file->FindServiceByName("WorkerService");
  ASSERT_NE(wd, nullptr);
  for (const char* m : {"LeaseJob", "Heartbeat", "UploadResult", "UploadCheckpoint", "DownloadCheckpoint",
                        "CompleteJob", "FailJob", "ReleaseJob"})
    EXPECT_NE(wd->FindMethodByName(m), nullptr) << m;
  EXPECT_TRUE(sd->FindMethodByName("DownloadResult")->server_streaming());
  EXPECT_TRUE(wd->FindMethodByName("UploadResult")->client_streaming());
  EXPECT_TRUE(wd->FindMethodByName("UploadCheckpoint")->client_streaming());
}

// Every scene key has a Scene field of the same name and matching type, and
// every Scene field is a scene key: the proto cannot drift from the schema.
TEST(Proto, SceneMatchesTheSolverSchema) {
  const pb::Descriptor* d = v1::Scene::descriptor();
  std::set<std::string> keys;
  for (const wetbed::SceneKeySpec& k : wetbed::scene_schema()) {
    keys.insert(k.name);
    const pb::FieldDescriptor* f = d->FindFieldByName(k.name);
    ASSERT_NE(f, nullptr) << "scene key " << k.name << " has no field in wetbed.v1.Scene";
    EXPECT_FALSE(f->is_repeated()) << k.name;
    switch (k.kind) {
      case wetbed::ValueKind::Real:
        EXPECT_EQ(f->type(), pb::FieldDescriptor::TYPE_DOUBLE) << k.name;
        EXPECT_TRUE(f->has_optional_keyword()) << k.name;
        break;
      case wetbed::ValueKind::Int:
        EXPECT_EQ(f->type(), pb::FieldDescriptor::TYPE_INT64) << k.name;
        EXPECT_TRUE(f->has_optional_keyword()) << k.name;
        break;
      case wetbed::ValueKind::Bool:
        EXPECT_EQ(f->type(), pb::FieldDescriptor::TYPE_BOOL) << k.name;
        EXPECT_TRUE(f->has_optional_keyword()) << k.name;
        break;
      case wetbed::ValueKind::Vector:
        ASSERT_EQ(f->type(), pb::FieldDescriptor::TYPE_MESSAGE) << k.name;
        EXPECT_EQ(f->message_type(), v1::Vec3::descriptor()) << k.name;
        break;
      case wetbed::ValueKind::Text:
        if (k.choices.empty()) {
          EXPECT_EQ(f->type(), pb::FieldDescriptor::TYPE_STRING) << k.name;
          EXPECT_TRUE(f->has_optional_keyword()) << k.name;
        } else {
          ASSERT_EQ(f->type(), pb::FieldDescriptor::TYPE_ENUM) << k.name;
          const pb::EnumDescriptor* e = f->enum_type();
          ASSERT_GE(e->value_count(), 1);
          EXPECT_EQ(e->value(0)->number(), 0);
          EXPECT_EQ(scene_text(*e->value(0)), "unspecified") << k.name;
          std::set<std::string> texts;
          for (int i = 1; i < e->value_count(); ++i) texts.insert(scene_text(*e->value(i)));
          EXPECT_EQ(texts, std::set<std::string>(k.choices.begin(), k.choices.end())) << k.name;
        }
        break;
    }
  }
  for (int i = 0; i < d->field_count(); ++i)
    EXPECT_TRUE(keys.count(d->field(i)->name())) << "Scene field " << d->field(i)->name() << " is no scene key";
  EXPECT_EQ(static_cast<size_t>(d->field_count()), keys.size());
}
