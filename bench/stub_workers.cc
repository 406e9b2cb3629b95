// stub_workers: N simulated workers in one process, for the coordinator
// scale harness (bench/coordinator_scale.py). Not a worker: it computes no
// lifetime.
//
//   stub_workers --workers=N --capacity=C --delay_ms=D --port_file=F
//
// Each simulated worker has its own port on 127.0.0.1, its own instance id
// and C slots; a job occupies a slot for D ms (queued behind the slot's
// earlier jobs) and a call is answered when its last job is done. Answers
// are derived from the job (its lineage key and task seeds), so a run is
// deterministic: the fitness of a task is q - (50 + 0.1 u), with q the sum
// over the lineage's steps of a draw in [-0.5, 0.5) from each step's key
// (heritable, as a real landscape, clamped to [-40, 40]; --random_fitness:
// 0) and u from the key
// and the task seed (--random_fitness: 10 u), the genome's hash is the
// lineage's stored hash where it has one (an elite), else a mix of its key, and
// its learning rate is 0.01. The port file lists one port per line; SIGTERM
// stops it and prints its CPU time.
#include <sys/resource.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <fstream>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <queue>
#include <thread>
#include <unordered_map>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/strings/numbers.h"
#include "common/evolution/lineage.h"
#include "glog/logging.h"
#include "grpcpp/grpcpp.h"
#include "mlin/v1/service.grpc.pb.h"
#include "proto/grpc_util.h"
#include "wire/codec.h"

ABSL_FLAG(int, workers, 32, "simulated workers (one port each)");
ABSL_FLAG(int, capacity, 4, "slots per simulated worker (its threads)");
ABSL_FLAG(double, delay_ms, 100, "time one job holds a slot");
ABSL_FLAG(std::string, port_file, "", "write the ports here, one per line");
ABSL_FLAG(bool, random_fitness, false,
          "an independent fitness per genome instead of a heritable one");
ABSL_FLAG(std::string, call_trace, "",
          "at exit, write a line per stream call answered: call id, and when "
          "it was received, planned, due and sent, in CLOCK_MONOTONIC "
          "nanoseconds (bench/coordinator_scale.py --trace)");
ABSL_FLAG(int, lineage_cache_mb, 64,
          "each simulated worker's lineage cache, as mlin_worker's: it holds "
          "what fits of the genomes it answered (and their parents), least "
          "recently used out, and answers a job based on one it does not "
          "hold "
          "base_missing");

namespace mlin {
namespace {

using Clock = std::chrono::steady_clock;

struct SimWorker {
  std::vector<Clock::time_point> slot_free;
  uint64_t instance = 0;
  // Its simulated lineage cache: the quality of each genome held, by
  // lineage key, least recently used first out (as mlin_worker's).
  std::list<LineageKey> held_order;  // most recent last
  std::unordered_map<LineageKey,
                     std::pair<double, std::list<LineageKey>::iterator>,
                     LineageKeyHash>
      held;
};

class StubStream;

// --call_trace: per stream call, its id and its received, planned, due and
// sent times (steady clock, nanoseconds).
class CallTrace {
 public:
  static int64_t Ns(Clock::time_point t) {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(
               t.time_since_epoch())
        .count();
  }
  void Planned(uint64_t id, Clock::time_point received, Clock::time_point due) {
    std::lock_guard<std::mutex> lock(mu_);
    index_[id] = rows_.size();
    rows_.push_back(
        {static_cast<int64_t>(id), Ns(received), Ns(Clock::now()), Ns(due), 0});
  }
  void Sent(uint64_t id) {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = index_.find(id);
    if (it != index_.end()) rows_[it->second][4] = Ns(Clock::now());
  }
  void Write(const std::string& path) {
    std::lock_guard<std::mutex> lock(mu_);
    FILE* f = std::fopen(path.c_str(), "w");
    if (!f) return;
    for (const auto& r : rows_) {
      std::fprintf(f, "%lld %lld %lld %lld %lld\n",
                   static_cast<long long>(r[0]), static_cast<long long>(r[1]),
                   static_cast<long long>(r[2]), static_cast<long long>(r[3]),
                   static_cast<long long>(r[4]));
    }
    std::fclose(f);
  }

 private:
  std::mutex mu_;
  std::vector<std::array<int64_t, 5>> rows_;
  std::unordered_map<uint64_t, size_t> index_;
};
CallTrace* g_trace = nullptr;  // set by --call_trace

// An answer waiting for its time: a unary call's reactor, or a stream's
// response.
struct Due {
  Clock::time_point at;
  grpc::ServerUnaryReactor* reactor = nullptr;
  StubStream* stream = nullptr;
  std::shared_ptr<v1::EvaluateResponse> response;           // stream answers
  bool operator<(const Due& o) const { return at > o.at; }  // min-heap
};

class StubService final : public v1::Worker::CallbackService {
 public:
  StubService(int capacity, double delay_ms, bool random_fitness,
              int64_t cache_bytes)
      : capacity_(capacity),
        random_fitness_(random_fitness),
        cache_bytes_(cache_bytes),
        cache_entries_(cache_bytes / GenomeCache::EntryBytes()),
        delay_(std::chrono::duration_cast<Clock::duration>(
            std::chrono::duration<double, std::milli>(delay_ms))),
        timer_([this] { TimerLoop(); }) {}
  ~StubService() override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopping_ = true;
    }
    cv_.notify_all();
    timer_.join();
  }

  void AddWorker(int port) {
    SimWorker w;
    w.slot_free.assign(capacity_, Clock::time_point{});
    w.instance = Mix64(0x57ab0000ULL + port);
    workers_[port] = w;
  }

  grpc::ServerUnaryReactor* Evaluate(grpc::CallbackServerContext* ctx,
                                     const v1::EvaluateRequest* req,
                                     v1::EvaluateResponse* resp) override {
    grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
    SimWorker* w = Find(ctx);
    if (!w) {
      reactor->Finish(grpc::Status(grpc::StatusCode::NOT_FOUND, "no worker"));
      return reactor;
    }
    Clock::time_point done;
    if (grpc::Status st = Plan(w, *req, resp, &done); !st.ok()) {
      reactor->Finish(st);
      return reactor;
    }
    Due d;
    d.at = done;
    d.reactor = reactor;
    Schedule(std::move(d));
    return reactor;
  }

  grpc::ServerBidiReactor<v1::EvaluateRequest, v1::EvaluateResponse>*
  EvaluateStream(grpc::CallbackServerContext* ctx) override;

  // The answers of a request and when they are due (its last job's slot).
  grpc::Status Plan(SimWorker* w, const v1::EvaluateRequest& req,
                    v1::EvaluateResponse* resp, Clock::time_point* done) {
    *done = Clock::time_point{};
    const Clock::time_point now = Clock::now();
    auto validated = ValidateRequest(req);
    if (!validated.ok()) {
      LOG(ERROR) << "the coordinator sent an invalid request: "
                 << validated.status();
      return ToGrpcStatus(validated.status());
    }
    if (validated->lifetime.env_kind != EnvKind::kNav2d) {
      // Its answers are shaped like the navigation task's.
      return grpc::Status(grpc::StatusCode::UNIMPLEMENTED,
                          "the stub workers answer nav2d only");
    }
    std::vector<Chain> chains(validated->jobs.size());
    for (size_t k = 0; k < validated->jobs.size(); ++k) {
      const ValidatedRequest::Job& job = validated->jobs[k];
      std::lock_guard<std::mutex> lock(mu_);
      v1::GenomeResult* out = resp->add_results();
      Answer(w, job, req.jobs(static_cast<int>(k)), &chains,
             static_cast<int>(k), out);
      if (out->base_missing()) continue;  // no slot: nothing computed
      auto slot = std::min_element(w->slot_free.begin(), w->slot_free.end());
      *slot = std::max(*slot, now) + delay_;
      *done = std::max(*done, *slot);
    }
    return grpc::Status::OK;
  }

  void Schedule(Due d) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      due_.push(std::move(d));
    }
    cv_.notify_one();
  }

  SimWorker* Find(grpc::CallbackServerContext* ctx) {
    const grpc::string_ref authority = ctx->ExperimentalGetAuthority();
    const std::string a(authority.data(), authority.size());
    int port = 0;
    if (!absl::SimpleAtoi(a.substr(a.rfind(':') + 1), &port)) return nullptr;
    auto it = workers_.find(port);  // read-only after start-up
    return it == workers_.end() ? nullptr : &it->second;
  }

  grpc::ServerUnaryReactor* GetInfo(grpc::CallbackServerContext* ctx,
                                    const v1::WorkerInfoRequest*,
                                    v1::WorkerInfo* info) override {
    grpc::ServerUnaryReactor* reactor = ctx->DefaultReactor();
    static const v1::WorkerInfo local =
        LocalWorkerInfo(capacity_, cache_bytes_);
    *info = local;
    if (SimWorker* w = Find(ctx)) info->set_instance(w->instance);
    info->set_isa("stub");
    info->set_streams(true);
    reactor->Finish(grpc::Status::OK);
    return reactor;
  }

 private:
  // The job as the worker's validation decodes it (lineage prefixes shared
  // within the request resolved), so the coordinator's requests are checked
  // here too.
  static double Unit(uint64_t bits) {
    return static_cast<double>(bits >> 11) * 0x1p-53;
  }

  void Remember(SimWorker* w, const LineageKey& key, double quality) {
    if (cache_entries_ <= 0) return;
    auto it = w->held.find(key);
    if (it != w->held.end()) {
      w->held_order.splice(w->held_order.end(), w->held_order,
                           it->second.second);
      return;
    }
    w->held_order.push_back(key);
    w->held.emplace(key,
                    std::make_pair(quality, std::prev(w->held_order.end())));
    while (static_cast<int64_t>(w->held_order.size()) > cache_entries_) {
      w->held.erase(w->held_order.front());
      w->held_order.pop_front();
    }
  }

  // The keys and qualities of a request's lineage prefixes, by depth (from
  // its base for a based lineage): a job sharing an earlier one's history
  // starts from that job's, so a call's lineages cost their own steps, not
  // ~250 keys each.
  struct Chain {
    std::vector<LineageKey> keys;
    std::vector<double> quality;
  };

  void Answer(SimWorker* w, const ValidatedRequest::Job& job,
              const v1::GenomeJob& raw, std::vector<Chain>* chains, int k,
              v1::GenomeResult* out) {
    uint64_t key = 0;
    bool hash_known = false;
    uint64_t hash = 0;
    // Heritable quality: each mutation step adds a uniform draw from its
    // key, so a child is its parent plus one step, as in a real run's
    // landscape (selection keeps improving lines, and a champion is mostly
    // a recent descendant of the last one), not an independent draw per
    // genome (--random_fitness).
    double quality = 0;
    if (job.has_lineage) {
      const FlatLineage& l = job.lineage;
      Chain& c = (*chains)[k];
      size_t from = 0;  // steps of l.steps already in c
      if (l.has_base) {
        auto it = w->held.find(l.base_key);
        if (it == w->held.end()) {
          out->set_id(job.id);
          out->set_base_missing(true);
          return;
        }
        w->held_order.splice(w->held_order.end(), w->held_order,
                             it->second.second);  // used: most recent
        c.keys.assign(1, l.base_key);
        c.quality.assign(1, it->second.first);
      } else if (raw.lineage().prefix_job() > 0) {
        // Validated: an earlier whole lineage with at least this prefix.
        const Chain& e = (*chains)[raw.lineage().prefix_job() - 1];
        from = static_cast<size_t>(raw.lineage().prefix_steps());
        c.keys.assign(e.keys.begin(), e.keys.begin() + from + 1);
        c.quality.assign(e.quality.begin(), e.quality.begin() + from + 1);
      } else {
        c.keys.assign(1, KeyOf(l.init));
        c.quality.assign(1, 0.0);
      }
      for (size_t d = from; d < l.steps.size(); ++d) {
        const LineageKey next = KeyOf(c.keys.back(), l.steps[d]);
        c.keys.push_back(next);
        c.quality.push_back(c.quality.back() + Unit(Mix64(next.lo)) - 0.5);
      }
      key = c.keys.back().lo;
      quality = c.quality.back();
      // As a worker's cache: the genome and its parent.
      if (!l.steps.empty()) {
        Remember(w, c.keys[c.keys.size() - 2], c.quality[c.quality.size() - 2]);
      }
      Remember(w, c.keys.back(), quality);
      hash_known = l.hash_known;
      hash = l.hash;
    } else {
      key = ParamHash(*job.genome);
    }
    if (random_fitness_) quality = 0;
    out->set_id(job.id);
    double sum = 0;
    for (const TaskSpec& t : job.tasks) {
      const double u = Unit(Mix64(key ^ t.seed));
      v1::TaskResult* r = out->add_tasks();
      // The task noise is small next to a step's quality unless
      // --random_fitness, where it is all there is.
      // Inside the plausible range (the best any path can score, and the
      // worst) whatever the depth.
      r->set_eval_return(std::clamp(quality, -40.0, 40.0) -
                         (50 + (random_fitness_ ? 10 : 0.1) * u));
      r->set_fitness(r->eval_return());
      r->set_episodes(1);
      r->set_final_distance(0.5);
      sum += r->fitness();
    }
    out->set_fitness(sum);
    out->set_learning_rate(0.01);
    out->set_param_hash(hash_known ? hash : Mix64(key));
  }

  void TimerLoop() {
    std::unique_lock<std::mutex> lock(mu_);
    for (;;) {
      if (stopping_) return;
      if (due_.empty()) {
        cv_.wait(lock);
        continue;
      }
      const Due next = due_.top();
      if (Clock::now() < next.at) {
        cv_.wait_until(lock, next.at);
        continue;
      }
      due_.pop();
      lock.unlock();
      Deliver(next);
      lock.lock();
    }
  }

  static void Deliver(const Due& d);

  const int capacity_;
  const bool random_fitness_;
  const int64_t cache_bytes_;
  const int64_t cache_entries_;  // genomes each simulated worker holds
  const Clock::duration delay_;
  std::map<int, SimWorker> workers_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::priority_queue<Due> due_;
  bool stopping_ = false;
  std::thread timer_;
};

// One EvaluateStream: every request planned as a unary call is, its answer
// written (one write at a time) when due.
class StubStream : public grpc::ServerBidiReactor<v1::EvaluateRequest,
                                                  v1::EvaluateResponse> {
 public:
  StubStream(StubService* service, SimWorker* worker)
      : service_(service), worker_(worker) {
    StartRead(&in_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {
      bool finish;
      {
        std::lock_guard<std::mutex> lock(mu_);
        reads_done_ = true;
        finish = ShouldFinish();
      }
      if (finish) Finish(grpc::Status::OK);
      return;
    }
    const Clock::time_point received = Clock::now();
    Due d;
    d.stream = this;
    d.response = std::make_shared<v1::EvaluateResponse>();
    grpc::Status st = service_->Plan(worker_, in_, d.response.get(), &d.at);
    d.response->set_call_id(in_.call_id());
    if (!st.ok()) {
      d.response->clear_results();
      d.response->set_error_code(st.error_code());
      d.response->set_error_message(st.error_message());
      d.at = Clock::now();
    }
    if (g_trace) g_trace->Planned(in_.call_id(), received, d.at);
    in_.Clear();
    {
      std::lock_guard<std::mutex> lock(mu_);
      ++pending_;
    }
    service_->Schedule(std::move(d));
    StartRead(&in_);
  }

  void Send(std::shared_ptr<v1::EvaluateResponse> r) {
    if (g_trace) g_trace->Sent(r->call_id());
    const v1::EvaluateResponse* next = nullptr;
    {
      std::lock_guard<std::mutex> lock(mu_);
      --pending_;
      out_.push_back(std::move(r));
      if (!writing_) {
        writing_ = true;
        next = out_.front().get();
      }
    }
    if (next) StartWrite(next);
  }

  void OnWriteDone(bool ok) override {
    const v1::EvaluateResponse* next = nullptr;
    bool finish = false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      out_.pop_front();
      if (!ok) out_.clear();
      if (!out_.empty()) {
        next = out_.front().get();
      } else {
        writing_ = false;
        finish = ShouldFinish();
      }
    }
    if (next) StartWrite(next);
    if (finish) Finish(grpc::Status::OK);
  }

  void OnDone() override { delete this; }

 private:
  bool ShouldFinish() {
    if (!reads_done_ || pending_ > 0 || writing_ || finished_) return false;
    finished_ = true;
    return true;
  }

  StubService* const service_;
  SimWorker* const worker_;
  v1::EvaluateRequest in_;
  std::mutex mu_;
  std::deque<std::shared_ptr<v1::EvaluateResponse>> out_;  // front: writing
  int pending_ = 0;
  bool writing_ = false, reads_done_ = false, finished_ = false;
};

grpc::ServerBidiReactor<v1::EvaluateRequest, v1::EvaluateResponse>*
StubService::EvaluateStream(grpc::CallbackServerContext* ctx) {
  SimWorker* w = Find(ctx);
  if (!w) {
    // A reactor that ends at once.
    class Refuse : public grpc::ServerBidiReactor<v1::EvaluateRequest,
                                                  v1::EvaluateResponse> {
     public:
      Refuse() {
        Finish(grpc::Status(grpc::StatusCode::NOT_FOUND, "no worker"));
      }
      void OnDone() override { delete this; }
    };
    return new Refuse;
  }
  return new StubStream(this, w);
}

void StubService::Deliver(const Due& d) {
  if (d.reactor) {
    d.reactor->Finish(grpc::Status::OK);
  } else {
    d.stream->Send(d.response);
  }
}

int Main() {
  const int n = absl::GetFlag(FLAGS_workers);
  const int capacity = absl::GetFlag(FLAGS_capacity);
  if (n < 1 || n > 8192 || capacity < 1 || capacity > 64) {
    std::fprintf(stderr, "--workers in [1, 8192], --capacity in [1, 64]\n");
    return 2;
  }
  const int cache_mb = absl::GetFlag(FLAGS_lineage_cache_mb);
  if (absl::Status st = CheckLineageCacheMb(cache_mb); !st.ok()) {
    std::fprintf(stderr, "%s\n", std::string(st.message()).c_str());
    return 2;
  }
  CallTrace trace;
  if (!absl::GetFlag(FLAGS_call_trace).empty()) g_trace = &trace;
  StubService service(capacity, absl::GetFlag(FLAGS_delay_ms),
                      absl::GetFlag(FLAGS_random_fitness),
                      int64_t{cache_mb} << 20);
  grpc::ServerBuilder builder;
  std::vector<int> ports(n, 0);
  for (int i = 0; i < n; ++i) {
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(),
                             &ports[i]);
  }
  builder.RegisterService(&service);
  builder.SetMaxReceiveMessageSize(kMaxMessageBytes);
  builder.SetMaxSendMessageSize(kMaxMessageBytes);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server) {
    std::fprintf(stderr, "stub_workers: cannot start (file descriptors?)\n");
    return 1;
  }
  for (int p : ports) service.AddWorker(p);
  if (const std::string pf = absl::GetFlag(FLAGS_port_file); !pf.empty()) {
    const std::string tmp = pf + ".tmp";
    {
      std::ofstream out(tmp);
      for (int p : ports) out << p << "\n";
    }
    std::rename(tmp.c_str(), pf.c_str());
  }
  LOG(INFO) << "stub_workers: " << n << " workers x " << capacity
            << " slots on 127.0.0.1";
  const int sig = WaitForTerminationSignal();
  server->Shutdown(std::chrono::system_clock::now() + std::chrono::seconds(1));
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  if (g_trace) g_trace->Write(absl::GetFlag(FLAGS_call_trace));
  std::printf("stub_workers cpu_s %.3f (signal %d)\n",
              ru.ru_utime.tv_sec + ru.ru_utime.tv_usec * 1e-6 +
                  ru.ru_stime.tv_sec + ru.ru_stime.tv_usec * 1e-6,
              sig);
  return 0;
}

}  // namespace
}  // namespace mlin

int main(int argc, char** argv) {
  mlin::BlockTerminationSignals();
  absl::ParseCommandLine(argc, argv);
  FLAGS_logtostderr = true;
  google::InitGoogleLogging(argv[0]);
  return mlin::Main();
}
