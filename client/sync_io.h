// Blocking calls with deadlines. Beast's tcp_stream honours expires_after only on asynchronous
// operations, so each call starts one and runs a private io_context until it completes: the
// caller sees a plain synchronous call that cannot hang past its timeout.
#pragma once

#include <boost/asio/error.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/system/error_code.hpp>

namespace radbake::client {

// Starts an asynchronous operation with `initiate(handler)` and returns its error code once it
// has completed. Only this thread may run `io`.
template <typename Initiate>
boost::system::error_code run_to_completion(boost::asio::io_context& io, Initiate&& initiate) {
  boost::system::error_code result;
  bool completed = false;
  initiate([&](boost::system::error_code ec, auto&&...) {
    result = ec;
    completed = true;
  });
  io.restart();
  while (!completed && io.run_one() > 0) {
  }
  if (!completed) return boost::asio::error::operation_aborted;  // the context ran out of work first
  return result;
}

}  // namespace radbake::client
